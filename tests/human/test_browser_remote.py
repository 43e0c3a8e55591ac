"""A remote study in a real browser (Debian's Chromium): invitations, a kept token, the printed
public URL, and the same progress for every labeller (issue 30)."""

from __future__ import annotations

import re
from pathlib import Path

from reedrl.human.server import free_port
from reedrl.human.store import LabelStore
from tests.human.helpers import kill, make_store, start_label
from tests.human.test_browser import press, wait_query

POST_AS = """async ([path, body]) => {
  const response = await fetch(path, {method: "POST", credentials: "same-origin",
    headers: {"Content-Type": "application/json", "X-Reedrl": "1"}, body: JSON.stringify(body)});
  return response.status;
}"""


def test_an_invited_labeller_answers_as_themselves_only(browser, tmp_path: Path) -> None:
    make_store(tmp_path, queries=4).close()
    port = free_port()
    process, lines = start_label(tmp_path, port, "--invite", "alice", "--invite", "bob", lines=3)
    links = dict(line.removeprefix("invite ").split(": ", 1) for line in lines[1:])
    context = browser.new_context(viewport={"width": 1100, "height": 640})
    try:
        page = context.new_page()
        page.goto(links["alice"])
        page.wait_for_function("() => document.getElementById('labeller').disabled")
        assert page.input_value("#labeller") == "alice"  # the name is the invitation's, fixed
        first = wait_query(page)
        press(page, "1")
        wait_query(page, after=first)
        # From alice's page, requests in bob's name are refused: lease, answer and undo.
        assert page.evaluate(POST_AS, ["/api/next", {"labeller": "bob"}]) == 403
        answer = {"query_id": first + 1, "labeller": "bob", "choice": "left", "client_id": "forged-answer-0001"}
        assert page.evaluate(POST_AS, ["/api/answer", answer]) == 403
        assert page.evaluate(POST_AS, ["/api/undo", {"labeller": "bob"}]) == 403
        assert page.evaluate(POST_AS, ["/api/undo", {"labeller": "alice"}]) == 200  # her own: allowed
        answers = LabelStore(tmp_path / "human" / "labels.sqlite").answers()
        assert answers == []  # only alice answered, and she took it back
    finally:
        context.close()
        kill(process)


def test_a_labellers_token_cookie_survives_a_server_restart(browser, tmp_path: Path) -> None:
    make_store(tmp_path, queries=4).close()
    port = free_port()
    process, [line] = start_label(tmp_path, port, "--host", "0.0.0.0")
    token = line.rsplit("?token=", 1)[1]
    context = browser.new_context(viewport={"width": 1100, "height": 640})
    try:
        page = context.new_page()
        page.goto(f"http://127.0.0.1:{port}/?token={token}&labeller=carol")  # the printed link, on this machine
        first = wait_query(page)
        press(page, "1")
        kill(process)
        process, [again] = start_label(tmp_path, port, "--host", "0.0.0.0")
        assert again.rsplit("?token=", 1)[1] == token  # the run keeps its token
        page.goto(f"http://127.0.0.1:{port}/?labeller=carol")  # no token in the URL: the cookie is enough
        second = wait_query(page, after=first)
        press(page, "2")
        answers = LabelStore(tmp_path / "human" / "labels.sqlite").answers()
        assert [(a["query"], a["labeller"]) for a in answers] == [(first, "carol"), (second, "carol")]
    finally:
        context.close()
        kill(process)


def test_the_printed_public_url_opens_the_page(browser, tmp_path: Path) -> None:
    """With ``--host 0.0.0.0`` the URL printed is this machine's name or address (not 0.0.0.0):
    a browser that opens it, as a labeller elsewhere would, gets the page and a query."""
    make_store(tmp_path, queries=2).close()
    port = free_port()
    process, [line] = start_label(tmp_path, port, "--host", "0.0.0.0")
    url = line.split(" at ", 1)[1]
    assert re.match(rf"http://[^/]+:{port}/\?token=", url) and "0.0.0.0" not in url and "127.0.0.1" not in url
    context = browser.new_context(viewport={"width": 1100, "height": 640})
    try:
        page = context.new_page()
        page.goto(url + "&labeller=dave")
        wait_query(page)
        assert page.url.split("?")[0] == url.split("?")[0]  # the token was swapped for a cookie, same origin
        press(page, "e")
        assert [a["labeller"] for a in LabelStore(tmp_path / "human" / "labels.sqlite").answers()] == ["dave"]
    finally:
        context.close()
        kill(process)


def test_two_labellers_see_the_same_progress(browser, tmp_path: Path) -> None:
    """Issue 30: the header could show 8/10 while the banner said 10/10, and lagged with two
    labellers. Every count comes from the server, after every answer and every 2 s poll."""
    make_store(tmp_path, queries=4).close()
    port = free_port()
    process, _ = start_label(tmp_path, port)
    contexts = [browser.new_context(viewport={"width": 1100, "height": 640}) for _ in range(2)]
    try:
        pages = []
        for context, name in zip(contexts, ("erin", "frank"), strict=True):
            page = context.new_page()
            page.goto(f"http://127.0.0.1:{port}/?labeller={name}")
            pages.append(page)
        for page in pages:
            wait_query(page)
        for answered, page in enumerate(pages + pages, start=1):
            press(page, "1")
            for other in pages:  # both headers, within one poll
                other.wait_for_function("(n) => document.getElementById('progress').textContent === `${n}/4`",
                                        arg=answered, timeout=5_000)
        for page in pages:
            page.wait_for_function("() => window.reedrl.state === 'waiting'")
            assert "4/4 answered" in page.text_content("#banner") and page.text_content("#progress") == "4/4"
        # A reload keeps the labeller's time per label (the server's mean of their stored answers).
        pages[0].reload()
        pages[0].wait_for_function("() => document.getElementById('pace').textContent.endsWith(' s')")
    finally:
        for context in contexts:
            context.close()
        kill(process)
