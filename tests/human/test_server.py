"""The labelling server's API over HTTP (FastAPI's TestClient): sessions, errors, leases, clips."""

from __future__ import annotations

import math
import socket
import threading
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")
from fastapi.testclient import TestClient  # noqa: E402

from reedrl.human.server import ServerError, ServerSettings, check_port, create_app, open_run, serve  # noqa: E402
from tests.human.helpers import make_store  # noqa: E402

HEADERS = {"X-Reedrl": "1"}
TOKEN = "t0ken-for-the-tests-0123456789"


def client(run_dir: Path, token: str | None = None, lease_s: float | None = None, **store_args) -> tuple[TestClient, object]:
    make_store(run_dir, **store_args).close()
    store, clips, settings = open_run(run_dir, lease_s=lease_s)
    settings.token = token
    settings.allowed_hosts = ("testserver", "127.0.0.1")
    return TestClient(create_app(store, clips, settings)), store


def answer(c: TestClient, query_id: int, choice: str, labeller: str = "alice", client_id: str | None = None, **extra):
    body = {"query_id": query_id, "labeller": labeller, "choice": choice,
            "client_id": client_id or f"c-{labeller}-{query_id}-{choice}", **extra}
    return c.post("/api/answer", json=body, headers=HEADERS)


def next_query(c: TestClient, labeller: str = "alice") -> dict | None:
    response = c.post("/api/next", json={"labeller": labeller}, headers=HEADERS)
    assert response.status_code == 200, response.text
    return response.json()["query"]


def test_a_full_session_over_http_gives_the_labels_the_choices_mean(tmp_path: Path) -> None:
    c, store = client(tmp_path, queries=4)
    assert "Which point" in c.get("/api/state").json()["instruction"]
    choices = ["left", "right", "equal", "skip"]
    seen = []
    for choice in choices:
        response = c.post("/api/next", json={"labeller": "alice"}, headers=HEADERS)
        assert "reward" not in response.text and "obs" not in response.text  # the page never learns the reward
        query = response.json()["query"]
        assert query is not None and query["session_size"] == 4
        seen.append(query["id"])
        response = answer(c, query["id"], choice, ms=1234, replays=1)
        assert response.status_code == 200 and response.json()["created"] is True
    assert next_query(c) is None  # nothing left: "waiting for the trainer"
    assert len(set(seen)) == 4
    assert store.done(seen) == sorted(seen)
    # Queries with an odd index show the first segment on the right (helpers.post_session).
    expected = {0: 1.0, 1: 1.0, 2: 0.5, 3: math.nan}  # index 0 left (first); index 1 right (first, swapped)
    for query_id in seen:
        row = store.query_row(query_id)
        label = store.label(query_id)
        want = expected[row["idx"]]
        assert (math.isnan(label) and math.isnan(want)) or label == want, (row, label)
    answers = store.answers()
    assert [a["labeller"] for a in answers] == ["alice"] * 4 and all(a["ms"] == 1234 for a in answers)
    assert c.get("/api/state").json()["progress"] == {"session": 0, "size": 4, "answered": 4, "open": 0}


def test_a_token_protects_every_route_but_health_and_is_swapped_for_a_cookie(tmp_path: Path) -> None:
    c, _ = client(tmp_path, token=TOKEN)
    assert c.post("/api/next", json={"labeller": "alice"}, headers=HEADERS).status_code == 401
    assert c.get("/api/state").status_code == 401
    assert c.get("/api/clip/1/left").status_code == 401
    assert c.get("/").status_code == 401
    assert c.get("/?token=wrong-token-wrong-token").status_code == 401
    assert c.get("/api/health").status_code == 200
    response = c.get(f"/?token={TOKEN}", follow_redirects=False)
    assert response.status_code == 303 and response.headers["location"] == "/"
    cookie = response.headers["set-cookie"].lower()
    assert "httponly" in cookie and "samesite=strict" in cookie
    c.cookies.set("reedrl_token", TOKEN)
    assert c.get("/").status_code == 200
    assert next_query(c) is not None


def test_bad_hosts_foreign_origins_and_unmarked_posts_are_refused(tmp_path: Path) -> None:
    c, _ = client(tmp_path)
    assert c.get("/api/state", headers={"Host": "evil.example:8765"}).status_code == 403
    assert c.post("/api/next", json={"labeller": "a"}, headers={**HEADERS, "Origin": "http://evil.example"}).status_code == 403
    assert c.post("/api/next", json={"labeller": "a"}, headers={**HEADERS, "Sec-Fetch-Site": "cross-site"}).status_code == 403
    assert c.post("/api/next", json={"labeller": "a"}).status_code == 403  # no X-Reedrl header (CSRF)
    response = c.post("/api/next", content=b"labeller=a", headers={**HEADERS, "Content-Type": "application/x-www-form-urlencoded"})
    assert response.status_code == 415
    assert "access-control-allow-origin" not in {k.lower() for k in c.get("/api/state").headers}
    assert c.options("/api/answer", headers={"Origin": "http://evil.example", "Access-Control-Request-Method": "POST"}).status_code == 403


def test_unknown_queries_and_clip_paths_are_404_second_answers_409(tmp_path: Path) -> None:
    c, _ = client(tmp_path, queries=2)
    assert answer(c, 999, "left").status_code == 404
    assert c.get("/api/clip/999/left").status_code == 404
    assert c.get("/api/clip/..%2F..%2Fconfig.json/left").status_code in (404, 422)
    assert c.get("/api/clip/1/../../labels.sqlite").status_code == 404
    assert c.get("/api/clip/1/middle").status_code == 422
    query = next_query(c)
    assert answer(c, query["id"], "left", client_id="first-answer").status_code == 200
    again = answer(c, query["id"], "left", client_id="first-answer")  # a resend: idempotent
    assert again.status_code == 200 and again.json()["created"] is False
    assert answer(c, query["id"], "right", client_id="second-answer").status_code == 409


def test_oversized_and_malformed_bodies_are_413_and_422(tmp_path: Path) -> None:
    c, _ = client(tmp_path)
    query = next_query(c)
    big = c.post("/api/answer", content=b'{"x": "' + b"a" * 5000 + b'"}', headers={**HEADERS, "Content-Type": "application/json"})
    assert big.status_code == 413
    assert answer(c, query["id"], "maybe").status_code == 422
    assert answer(c, query["id"], "left", labeller="bob smith").status_code == 422
    assert answer(c, query["id"], "left", ms=-5).status_code == 422
    assert answer(c, query["id"], "left", extra_field=1).status_code == 422
    assert answer(c, query["id"], "left", client_id="x").status_code == 422
    broken = c.post("/api/answer", content=b"{not json", headers={**HEADERS, "Content-Type": "application/json"})
    assert broken.status_code == 422
    assert c.post("/api/answer", json=[1, 2], headers=HEADERS).status_code == 422
    # None of those was recorded.
    assert answer(c, query["id"], "left").status_code == 200


def test_two_concurrent_labellers_get_different_queries_and_cannot_take_each_others(tmp_path: Path) -> None:
    c, store = client(tmp_path, queries=6)
    got: dict[str, list[int]] = {"alice": [], "bob": []}
    barrier = threading.Barrier(2)

    def work(name: str) -> None:
        barrier.wait()
        while (query := next_query(c, name)) is not None:
            got[name].append(query["id"])
            assert answer(c, query["id"], "left", labeller=name).status_code == 200

    threads = [threading.Thread(target=work, args=(name,)) for name in got]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    everything = got["alice"] + got["bob"]
    assert sorted(everything) == list(range(1, 7)) and len(set(everything)) == 6  # each answered exactly once
    assert len(store.answers()) == 6


def test_a_lease_is_kept_on_reload_refused_to_others_and_expires(tmp_path: Path) -> None:
    c, store = client(tmp_path, queries=2, lease_s=60.0)
    now = [1_000.0]
    store.clock = lambda: now[0]  # leases expire when the test says, not when the machine is slow
    alice = next_query(c, "alice")
    now[0] += 59.0
    assert next_query(c, "alice")["id"] == alice["id"]  # a reloaded page gets its lease back (renewed)
    bob = next_query(c, "bob")
    assert bob["id"] != alice["id"]
    assert answer(c, alice["id"], "left", labeller="bob").status_code == 409  # leased to alice
    now[0] += 59.0
    assert next_query(c, "carol") is None  # alice's renewed lease and bob's still hold
    # Both leases lapse: the query alice left goes to carol.
    now[0] += 2.0
    carol = next_query(c, "carol")
    assert carol["id"] == min(alice["id"], bob["id"])


def test_undo_takes_back_the_last_answer_until_the_trainer_closes_its_query(tmp_path: Path) -> None:
    c, store = client(tmp_path, queries=2)
    first = next_query(c)
    assert answer(c, first["id"], "left").status_code == 200
    response = c.post("/api/undo", json={"labeller": "alice"}, headers=HEADERS)
    assert response.status_code == 200 and response.json()["query_id"] == first["id"]
    assert next_query(c)["id"] == first["id"]  # asked again
    assert answer(c, first["id"], "right", client_id="after-undo").status_code == 200
    assert store.label(first["id"]) == 0.0
    store.close_queries([first["id"]])
    assert c.post("/api/undo", json={"labeller": "alice"}, headers=HEADERS).status_code == 409


def test_redundant_queries_go_to_k_labellers_with_an_agreement_statistic(tmp_path: Path) -> None:
    c, store = client(tmp_path, queries=2, needed=2)
    for name, choices in (("alice", ["left", "left"]), ("bob", ["left", "right"])):
        for choice in choices:
            query = next_query(c, name)
            assert answer(c, query["id"], choice, labeller=name).status_code == 200
    assert next_query(c, "carol") is None  # both queries have their two answers
    stats = c.get("/api/state").json()["agreement"]
    assert stats["agreement/queries"] == 2.0 and stats["agreement/pairwise"] == 0.5
    labels = sorted(store.label(i) for i in (1, 2))
    assert labels == [0.5, 1.0]  # the mean of two disagreeing labels, and one agreed


def test_clips_are_h264_mp4_served_by_query_id_with_range_support(tmp_path: Path) -> None:
    c, _ = client(tmp_path, queries=1)
    query = next_query(c)
    response = c.get(query["left"])
    assert response.status_code == 200 and response.headers["content-type"] == "video/mp4"
    data = response.content
    assert data[4:8] == b"ftyp" and b"avc1" in data[:4096]  # an MP4 whose video track is H.264
    partial = c.get(query["right"], headers={"Range": "bytes=0-99"})
    assert partial.status_code == 206 and len(partial.content) == 100
    assert c.get(query["left"]).content == data  # rendered once, then served from the cache
    assert len(list((tmp_path / "human" / "clips").glob("*.mp4"))) == 2


def test_an_exposed_host_needs_a_token_and_a_taken_port_is_one_clear_error(tmp_path: Path) -> None:
    make_store(tmp_path).close()
    with pytest.raises(ServerError, match="needs a token"):
        serve(tmp_path, host="0.0.0.0", port=0)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(ServerError, match=f"human.port={port}: cannot listen on 127.0.0.1:{port}"):
            check_port("127.0.0.1", port)
    with pytest.raises(ServerError, match="no labelling store"):
        open_run(tmp_path / "elsewhere")


def test_settings_default_to_loopback() -> None:
    assert ServerSettings().allowed_hosts[0] == "127.0.0.1"


def test_the_origin_check_compares_scheme_host_and_port(tmp_path: Path) -> None:
    """Issue 30: ``http://127.0.0.1:9999`` passed for a server on 127.0.0.1:8765."""
    c, _ = client(tmp_path)
    host = {"Host": "127.0.0.1:8765"}

    def post(origin: str) -> int:
        return c.post("/api/next", json={"labeller": "a"}, headers={**HEADERS, **host, "Origin": origin}).status_code

    assert post("http://127.0.0.1:8765") == 200  # the page's own origin
    assert post("http://127.0.0.1:9999") == 403  # another port: another site's page
    assert post("https://127.0.0.1:8765") == 403  # another scheme
    assert post("http://localhost:8765") == 403  # another host
    assert post("null") == 403  # an opaque origin (a sandboxed frame, a file)
    # a Host without a port is port 80 for http, and an Origin's default port is dropped
    assert c.post("/api/next", json={"labeller": "a"}, headers={**HEADERS, "Host": "127.0.0.1", "Origin": "http://127.0.0.1"}).status_code == 200
    assert c.post("/api/next", json={"labeller": "a"}, headers={**HEADERS, "Host": "127.0.0.1", "Origin": "http://127.0.0.1:8080"}).status_code == 403


def test_the_favicon_is_served_without_the_token(tmp_path: Path) -> None:
    """Issue 30: ``/favicon.ico`` was a 404 (a 401 behind a token), noise on every page load."""
    c, _ = client(tmp_path, token=TOKEN)
    response = c.get("/favicon.ico")
    assert response.status_code == 200 and response.headers["content-type"].startswith("image/svg+xml")
    assert response.text.startswith("<svg")
    assert c.get("/api/state").status_code == 401  # everything else still needs it


def test_a_public_url_behind_a_tls_proxy_is_an_allowed_host_and_origin(tmp_path: Path) -> None:
    make_store(tmp_path / "proxied", queries=1).close()
    store, clips, settings = open_run(tmp_path / "proxied")
    settings.allowed_hosts = ("127.0.0.1", "study.example.org")
    settings.public_origins = ("https://study.example.org",)
    proxied = TestClient(create_app(store, clips, settings))
    headers = {**HEADERS, "Host": "study.example.org"}
    ok = proxied.post("/api/next", json={"labeller": "a"}, headers={**headers, "Origin": "https://study.example.org"})
    assert ok.status_code == 200  # the page loaded over https from the proxy, the request reaches us as http
    assert proxied.post("/api/next", json={"labeller": "a"}, headers={**headers, "Origin": "https://evil.example"}).status_code == 403
    assert proxied.post("/api/next", json={"labeller": "a"}, headers={**headers, "Origin": "null"}).status_code == 403


def test_an_invited_labeller_answers_and_undoes_only_as_themselves(tmp_path: Path) -> None:
    """Issue 30: anyone who reached the server could answer or undo under any name
    (``POST /api/undo {"labeller": "A"}`` from another client deleted A's answer)."""
    make_store(tmp_path, queries=4).close()
    store, clips, settings = open_run(tmp_path)
    settings.token = TOKEN
    settings.invites = {"alice": "alice-invite-token-0123456789", "bob": "bob-invite-token-0123456789"}
    settings.allowed_hosts = ("testserver",)
    app = create_app(store, clips, settings)
    alice, bob, host = TestClient(app), TestClient(app), TestClient(app)
    # each follows their link: the token becomes a cookie, the page is told its labeller
    landed = alice.get("/?token=alice-invite-token-0123456789", follow_redirects=False)
    assert landed.status_code == 303 and landed.headers["location"] == "/?labeller=alice"
    bob.get("/?token=bob-invite-token-0123456789")
    host.get(f"/?token={TOKEN}")
    assert alice.get("/api/state").json()["labeller"] == "alice" and host.get("/api/state").json()["labeller"] is None
    query = next_query(alice, "alice")
    assert answer(alice, query["id"], "left", labeller="alice").status_code == 200
    # bob cannot lease, answer or undo as alice
    assert bob.post("/api/next", json={"labeller": "alice"}, headers=HEADERS).status_code == 403
    assert answer(bob, next_query(bob, "bob")["id"], "right", labeller="alice").status_code == 403
    assert bob.post("/api/undo", json={"labeller": "alice"}, headers=HEADERS).status_code == 403
    assert alice.post("/api/undo", json={"labeller": "alice"}, headers=HEADERS).json()["query_id"] == query["id"]
    # a wrong invite token is refused like a wrong token
    stranger = TestClient(app)
    assert stranger.get("/?token=not-an-invite-0123456789").status_code == 401
    assert stranger.post("/api/next", json={"labeller": "alice"}, headers=HEADERS).status_code == 401
