"""The human-labelling CLI: one-line errors (extra, ffmpeg, port, bad settings) and ``reedrl label``."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from reedrl.human.server import free_port
from tests.human.helpers import SRC, kill, make_store, start_label, wait_healthy

HUMAN = ["train", "toy/point-reach", "--teacher", "human", "--steps", "300",
         "--set", "pebble.num_seed_steps=100", "--set", "pebble.num_unsup_steps=100",
         "--set", "pebble.feedback=4", "--set", "pebble.queries_per_session=4"]


def one_line_error(capsys: pytest.CaptureFixture[str], args: list[str], *fragments: str) -> None:
    from reedrl.interfaces.cli import main

    assert main(args) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("reedrl: error: "), lines
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_missing_extra_ffmpeg_busy_port_and_bad_settings_are_one_line_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from reedrl.human.clips import ffmpeg_exe

    args = [*HUMAN, "--out", str(tmp_path / "runs")]
    with monkeypatch.context() as patch:
        patch.setitem(sys.modules, "fastapi", None)  # as if the extra were not installed
        one_line_error(capsys, args, "reedrl[human]", "fastapi")
    with monkeypatch.context() as patch:
        patch.setenv("IMAGEIO_FFMPEG_EXE", str(tmp_path / "no-ffmpeg"))
        ffmpeg_exe.cache_clear()
        one_line_error(capsys, args, "ffmpeg is unavailable")
    ffmpeg_exe.cache_clear()
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        one_line_error(capsys, [*args, "--set", f"human.port={port}"], f"human.port={port}", "in use")
    one_line_error(capsys, [*args, "--set", "human.mode=later"], "human.mode", "wait, async")
    one_line_error(capsys, [*args, "--teacher", "humn"], "unknown teacher 'humn'", "human", "oracle")
    one_line_error(capsys, [*args, "--set", "human.redundancy=0"], "human.redundancy")
    one_line_error(capsys, [*args, "--set", "human.host=0.0.0.0", "--set", "human.token=short"], "human.token")
    one_line_error(capsys, [*args, "--algo", "prefppo", "--set", "prefppo.vector_env=async", "--set", "prefppo.num_envs=6",
                            "--steps", "900", "--set", "ppo.n_steps=50", "--set", "prefppo.unsup_steps=300", "--set", "pebble.session_every=300"],
                   "prefppo.vector_env=sync")
    assert not (tmp_path / "runs").exists()  # nothing written
    one_line_error(capsys, ["label", str(tmp_path)], "no labelling store")


def test_reedrl_label_serves_a_runs_store_and_an_exposed_host_needs_its_token(tmp_path: Path) -> None:
    make_store(tmp_path, queries=2).close()
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(SRC), MUJOCO_GL="egl")
    process = subprocess.Popen([sys.executable, "-m", "reedrl", "label", str(tmp_path), "--host", "0.0.0.0", "--port", str(port)],
                               env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_healthy(f"http://127.0.0.1:{port}", process)
        line = process.stdout.readline().strip()
        from reedrl.human.server import public_url

        # the machine's own name or address, never 0.0.0.0 (which opens nowhere else)
        assert line.startswith(f"label {tmp_path} at {public_url('0.0.0.0', port)}?token=") and "0.0.0.0" not in line
        token = line.rsplit("?token=", 1)[1]
        assert len(token) >= 24
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state")
        assert refused.value.code == 401
        request = urllib.request.Request(f"http://127.0.0.1:{port}/api/state", headers={"X-Reedrl-Token": token})
        with urllib.request.urlopen(request) as response:
            assert response.status == 200
    finally:
        kill(process)


def test_an_exposed_label_servers_token_survives_a_restart_until_new_token(tmp_path: Path) -> None:
    """Issue 30: ``reedrl label --host 0.0.0.0`` made a new token on every restart, logging
    every labeller out; the run keeps one (RUN/human/token), replaced only by --new-token."""
    make_store(tmp_path, queries=2).close()
    env = dict(os.environ, PYTHONPATH=str(SRC), MUJOCO_GL="egl")

    def printed_token(*extra: str) -> str:
        port = free_port()
        process = subprocess.Popen([sys.executable, "-m", "reedrl", "label", str(tmp_path), "--host", "0.0.0.0",
                                    "--port", str(port), *extra],
                                   env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            wait_healthy(f"http://127.0.0.1:{port}", process)
            return process.stdout.readline().strip().rsplit("?token=", 1)[1]
        finally:
            kill(process)

    first = printed_token()
    assert printed_token() == first  # a restart: the same token, the labellers' cookies still work
    rotated = printed_token("--new-token")
    assert rotated != first and printed_token() == rotated
    assert (tmp_path / "human" / "token").read_text().strip() == rotated
    assert (tmp_path / "human" / "token").stat().st_mode & 0o077 == 0  # owner-only


def test_offline_relabelling_of_a_finished_store_is_exported_like_synthetic_labels(tmp_path: Path, capsys) -> None:
    from reedrl.human.server import open_run
    from reedrl.interfaces.cli import main

    store = make_store(tmp_path, queries=3)
    while (shown := store.next_query("alice")) is not None:
        store.answer(shown.query_id, "alice", "left", f"client-{shown.query_id}-alice")
    store.close_queries([1, 2, 3])  # the trainer took them
    store.close()
    # Reopen for a second labeller: the server does it before serving (here, the store call it makes).
    store = open_run(tmp_path)[0]
    assert store.reopen_all() == 3
    assert store.next_query("alice") is None  # alice answered them all already
    while (shown := store.next_query("bob")) is not None:
        store.answer(shown.query_id, "bob", "right", f"client-{shown.query_id}-bob")
    assert main(["label", str(tmp_path), "--export", str(tmp_path / "relabelled.npz")]) == 0
    assert "exported 3 answered queries" in capsys.readouterr().out
    exported = np.load(tmp_path / "relabelled.npz")
    assert exported["labels"].tolist() == [0.5, 0.5, 0.5]  # alice and bob disagree on every one
    assert exported["labellers"].tolist() == ["alice;bob"] * 3
    assert exported["obs_1"].shape == (3, 8, 2) and set(exported["teachers"].tolist()) == {"human"}


def test_the_printed_url_is_the_public_one_and_opens_the_page(tmp_path: Path) -> None:
    """Issue 30: with --host 0.0.0.0 the printed URL was http://0.0.0.0:PORT/, which no other
    machine opens; --public-url is printed (with the token) and its host is allowed."""
    make_store(tmp_path, queries=1).close()
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(SRC), MUJOCO_GL="egl")
    public = f"http://127.0.0.1:{port}/"  # what a proxy or the machine's address would be
    process = subprocess.Popen([sys.executable, "-m", "reedrl", "label", str(tmp_path), "--host", "0.0.0.0", "--port", str(port),
                                "--public-url", public], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    try:
        wait_healthy(f"http://127.0.0.1:{port}", process)
        url = process.stdout.readline().strip().split(" at ", 1)[1]
        assert url.startswith(public + "?token=")
        import http.cookiejar

        browser = urllib.request.build_opener(urllib.request.HTTPCookieProcessor(http.cookiejar.CookieJar()))
        with browser.open(url) as response:  # the printed URL, as a labeller's browser opens it (cookies kept)
            assert response.status == 200 and b"<html" in response.read().lower()
    finally:
        kill(process)
    from reedrl.human.server import public_url

    assert "0.0.0.0" not in public_url("0.0.0.0", 8765) and "localhost" not in public_url("0.0.0.0", 8765)
    assert public_url("127.0.0.1", 8765) == "http://127.0.0.1:8765/"


def test_invitations_print_one_link_each_and_survive_a_restart(tmp_path: Path) -> None:
    make_store(tmp_path, queries=2).close()
    env = dict(os.environ, PYTHONPATH=str(SRC), MUJOCO_GL="egl")

    def printed(*extra: str) -> dict[str, str]:
        port = free_port()
        process = subprocess.Popen([sys.executable, "-m", "reedrl", "label", str(tmp_path), "--port", str(port),
                                    "--invite", "alice", "--invite", "bob", *extra],
                                   env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            wait_healthy(f"http://127.0.0.1:{port}", process)
            lines = [process.stdout.readline().strip() for _ in range(3)]
            for line in lines[1:]:  # each link lets its holder in as that labeller
                import http.cookiejar
                import json

                browser = urllib.request.build_opener(urllib.request.HTTPCookieProcessor(http.cookiejar.CookieJar()))
                name, url = line.removeprefix("invite ").split(": ", 1)
                with browser.open(url) as page:
                    assert page.status == 200 and page.url.endswith(f"/?labeller={name}")
                with browser.open(f"http://127.0.0.1:{port}/api/state") as state:
                    assert json.load(state)["labeller"] == name
        finally:
            kill(process)
        return {line.split(": ", 1)[0]: line.rsplit("?token=", 1)[1] for line in lines[1:]}

    links = printed()
    assert set(links) == {"invite alice", "invite bob"} and len(set(links.values())) == 2
    assert printed() == links  # a restart keeps every labeller's link
    assert (tmp_path / "human" / "invites.json").stat().st_mode & 0o077 == 0


def test_labelling_a_run_that_is_served_already_prints_its_url(tmp_path: Path) -> None:
    """Issue 30: ``reedrl label RUN`` on a run whose trainer serves it failed with "port in use"."""
    make_store(tmp_path, queries=1).close()
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(SRC), MUJOCO_GL="egl")
    first = subprocess.Popen([sys.executable, "-m", "reedrl", "label", str(tmp_path), "--port", str(port)],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_healthy(f"http://127.0.0.1:{port}", first)
        again = subprocess.run([sys.executable, "-m", "reedrl", "label", str(tmp_path), "--port", str(port)],
                               env=env, capture_output=True, text=True, timeout=60)
        assert again.returncode == 0, again.stderr
        assert f"already served at http://127.0.0.1:{port}/ (process {first.pid})" in again.stdout
    finally:
        kill(first)


def test_a_second_server_on_another_port_does_not_hide_the_first(tmp_path: Path) -> None:
    """A trainer serves its run on one port and ``reedrl label RUN --port OTHER --invite ...`` on
    another (the remote-study walkthrough): ``reedrl label RUN --port FIRST`` still finds the
    first server (each server is recorded by its port)."""
    make_store(tmp_path, queries=1).close()
    first_port, second_port = free_port(), free_port()
    env = dict(os.environ, PYTHONPATH=str(SRC), MUJOCO_GL="egl")
    first, _ = start_label(tmp_path, first_port)
    second = None
    try:
        second, _ = start_label(tmp_path, second_port, "--invite", "alice")
        again = subprocess.run([sys.executable, "-m", "reedrl", "label", str(tmp_path), "--port", str(first_port)],
                               env=env, capture_output=True, text=True, timeout=60)
        assert again.returncode == 0, again.stderr
        assert f"already served at http://127.0.0.1:{first_port}/" in again.stdout
    finally:
        kill(first)
        if second is not None:
            kill(second)
