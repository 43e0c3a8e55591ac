"""The labelling page in a real browser (Debian's Chromium through Playwright)."""

from __future__ import annotations

from pathlib import Path

import pytest

from reedrl.human.store import LabelStore, label_of
from tests.human.helpers import kill, start_server

KEYS = {"left": "1", "right": "2", "equal": "e", "skip": "s"}


def open_page(browser, port: int, labeller: str = "alice"):
    context = browser.new_context(viewport={"width": 1100, "height": 640})
    page = context.new_page()
    page.goto(f"http://127.0.0.1:{port}/?labeller={labeller}")
    return context, page


def wait_query(page, after: int | None = None, timeout: float = 60_000) -> int:
    """The id of the query the page shows once it shows one other than ``after`` and both its
    clips play (the page takes no answer before: a label for unseen clips)."""
    page.wait_for_function(
        "(after) => window.reedrl.query && window.reedrl.query.id !== after && window.reedrl.state === 'labelling'"
        " && window.reedrl.playing",
        arg=after, timeout=timeout,
    )
    return int(page.evaluate("window.reedrl.query.id"))


def press(page, key: str) -> None:
    answered = page.evaluate("window.reedrl.answered")
    page.keyboard.press(key)
    page.wait_for_function("(n) => window.reedrl.answered > n", arg=answered, timeout=60_000)


def wait_playing(page, timeout: float = 60_000) -> dict:
    """Both videos decoded and advancing: readyState >= 2 and currentTime moving."""
    page.wait_for_function(
        "() => ['left', 'right'].every(id => { const v = document.getElementById(id); return v.readyState >= 2 && v.currentTime > 0.05; })",
        timeout=timeout,
    )
    first = page.evaluate("['left','right'].map(id => document.getElementById(id).currentTime)")
    page.wait_for_timeout(300)
    later = page.evaluate("['left','right'].map(id => document.getElementById(id).currentTime)")
    state = page.evaluate(
        "['left','right'].map(id => { const v = document.getElementById(id); return [v.readyState, v.videoWidth, v.paused, v.error]; })"
    )
    return {"first": first, "later": later, "state": state}


def test_the_page_plays_both_clips(browser, toy_server) -> None:
    run_dir, port = toy_server
    context, page = open_page(browser, port)
    try:
        wait_query(page)
        played = wait_playing(page)
        for (ready, width, paused, error), before, after in zip(played["state"], played["first"], played["later"], strict=True):
            assert ready >= 2 and width == 32 and not paused and error is None
            assert after != before  # currentTime advances (the clips loop, so it may wrap)
        assert page.evaluate("document.getElementById('left').canPlayType('video/mp4; codecs=\"avc1.42E01E\"')") != ""
        assert "Which point" in page.text_content("#instruction")
        assert "10.0 fps" in page.text_content("#rate") or "10 fps" in page.text_content("#rate")
        assert "reward" not in page.content().lower().replace("reedrl", "")  # the reward is never shown
        # Speed and replay: "]" doubles the playback rate of both clips, "r" restarts them.
        page.keyboard.press("]")
        assert page.evaluate("['left','right'].map(id => document.getElementById(id).playbackRate)") == [2, 2]
        assert "speed 2x" in page.text_content("#rate")
        page.keyboard.press("r")
        page.wait_for_function("() => document.getElementById('left').currentTime < 0.4")
        # The next queries' clips are rendered while this one is shown.
        clips = run_dir / "human" / "clips"
        deadline = page.evaluate("Date.now()") + 30_000
        while len(list(clips.glob("*.mp4"))) < 6 and page.evaluate("Date.now()") < deadline:
            page.wait_for_timeout(200)
        assert len(list(clips.glob("*.mp4"))) >= 6  # this query's two and the next two queries'
        assert page.evaluate("window.reedrl.answered") == 0
    finally:
        context.close()


def test_a_session_labelled_by_key_presses(browser, toy_server) -> None:
    run_dir, port = toy_server
    context, page = open_page(browser, port)
    store = LabelStore(run_dir / "human" / "labels.sqlite")
    try:
        pressed: dict[int, str] = {}
        shown = None
        for key, choice in (("ArrowLeft", "left"), ("2", "right"), ("=", "equal"), ("s", "skip")):
            shown = wait_query(page, after=shown)
            pressed[shown] = choice
            press(page, key)
        page.wait_for_function("() => window.reedrl.state === 'waiting'")
        assert "waiting for the trainer" in page.text_content("#banner")
        answers = {a["query"]: a for a in store.answers()}
        assert {q: a["choice"] for q, a in answers.items()} == pressed
        assert all(a["labeller"] == "alice" and a["ms"] is not None and a["ms"] >= 0 for a in answers.values())
        # The recorded swap turns each on-screen choice into the first segment's label.
        for query_id, choice in pressed.items():
            want = label_of(choice, bool(store.query_row(query_id)["swapped"]))
            got = store.label(query_id)
            assert got == want or (got != got and want != want)
    finally:
        context.close()


def test_undo_by_key_asks_the_query_again(browser, toy_server) -> None:
    run_dir, port = toy_server
    context, page = open_page(browser, port)
    store = LabelStore(run_dir / "human" / "labels.sqlite")
    try:
        first = wait_query(page)
        press(page, "1")
        second = wait_query(page, after=first)
        page.keyboard.press("u")
        assert wait_query(page, after=second) == first
        assert store.answers() == []
        press(page, "2")
        assert [a["choice"] for a in store.answers()] == ["right"]
    finally:
        context.close()


def test_two_browser_contexts_get_different_queries(browser, toy_server) -> None:
    run_dir, port = toy_server
    alice_context, alice = open_page(browser, port, "alice")
    bob_context, bob = open_page(browser, port, "bob")
    try:
        seen = {"alice": [], "bob": []}
        for _ in range(2):
            for name, page in (("alice", alice), ("bob", bob)):
                after = seen[name][-1] if seen[name] else None
                seen[name].append(wait_query(page, after=after))
            assert seen["alice"][-1] != seen["bob"][-1]
            press(alice, "1")
            press(bob, "2")
        assert not set(seen["alice"]) & set(seen["bob"])
        answers = LabelStore(run_dir / "human" / "labels.sqlite").answers()
        assert sorted(a["query"] for a in answers) == [1, 2, 3, 4]
        assert {a["labeller"] for a in answers} == {"alice", "bob"}
    finally:
        alice_context.close()
        bob_context.close()


def test_the_server_sigkilled_and_restarted_mid_session_loses_and_duplicates_nothing(browser, tmp_path: Path) -> None:
    from reedrl.human.server import free_port
    from tests.human.helpers import make_store

    make_store(tmp_path, queries=4).close()
    port = free_port()
    server = start_server(tmp_path, port)
    context, page = open_page(browser, port)
    try:
        shown = wait_query(page)
        press(page, "1")
        held = wait_query(page, after=shown)  # leased to alice when the server dies
        kill(server)
        page.keyboard.press("2")  # answered while the server is down: kept by the page and resent
        page.wait_for_function("() => window.reedrl.state === 'offline'", timeout=20_000)
        assert "server offline" in page.text_content("#banner")
        server = start_server(tmp_path, port)
        page.wait_for_function("() => window.reedrl.answered >= 2", timeout=30_000)
        shown = wait_query(page, after=held)
        press(page, "e")
        shown = wait_query(page, after=shown)
        press(page, "s")
        page.wait_for_function("() => window.reedrl.state === 'waiting'")
        answers = LabelStore(tmp_path / "human" / "labels.sqlite").answers()
        assert sorted(a["query"] for a in answers) == [1, 2, 3, 4]  # each exactly once
        assert [a["choice"] for a in answers] == ["left", "right", "equal", "skip"]
    finally:
        context.close()
        kill(server)


if __name__ == "__main__":  # pragma: no cover
    pytest.main([__file__, "-q"])


def test_both_clips_start_together_with_a_start_mark_and_loop_in_step(browser, toy_server) -> None:
    """Issue 30: the two loops started out of step and had no start mark. Both clips start at 0
    once both can play, the start mark shows, each has a progress line, and at the end of a loop
    both start again together. No answer is taken before they play."""
    run_dir, port = toy_server
    context, page = open_page(browser, port)
    try:
        page.wait_for_function("() => window.reedrl.query && window.reedrl.state === 'labelling'")
        if not page.evaluate("window.reedrl.playing"):  # before playing: a key press is no answer
            page.keyboard.press("1")
            assert page.evaluate("window.reedrl.answered") == 0
        wait_query(page)
        times = page.evaluate("['left','right'].map(id => document.getElementById(id).currentTime)")
        assert abs(times[0] - times[1]) < 0.15, times  # in step
        page.wait_for_function("() => window.reedrl.loops >= 2", timeout=30_000)  # toy clips: 8 frames at 10 fps
        for _ in range(5):
            times = page.evaluate("['left','right'].map(id => document.getElementById(id).currentTime)")
            assert abs(times[0] - times[1]) < 0.15, times  # still in step after restarts
            page.wait_for_timeout(130)
        page.keyboard.press("r")  # replay shows the mark on both
        assert page.evaluate("['left','right'].every(id => document.getElementById('mark-' + id).classList.contains('on'))")
        page.wait_for_timeout(400)
        widths = page.evaluate("['left','right'].map(id => parseFloat(document.getElementById('bar-' + id).style.width))")
        assert all(0 < w <= 100 for w in widths), widths
    finally:
        context.close()


def test_an_answer_right_after_an_undo_keeps_the_time_spent_on_the_query(browser, toy_server) -> None:
    """Issue 30: an answer right after an undo recorded 223 ms. The query's second answer adds
    the time of the undone one: the time a person spent judging it."""
    run_dir, port = toy_server
    context, page = open_page(browser, port)
    store = LabelStore(run_dir / "human" / "labels.sqlite")
    try:
        first = wait_query(page)
        page.wait_for_timeout(1200)
        press(page, "1")
        second = wait_query(page, after=first)
        page.keyboard.press("u")
        assert wait_query(page, after=second) == first
        press(page, "2")  # at once
        (answer,) = store.answers()
        assert answer["query"] == first and answer["choice"] == "right"
        assert answer["ms"] >= 1200, answer
    finally:
        context.close()
