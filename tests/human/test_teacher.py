"""The human teacher in-process (no server): wait and async modes, the log as the truth, states."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi")

from reedrl.data.preferences import PreferenceDataset  # noqa: E402
from reedrl.data.replay import ReplayBuffer  # noqa: E402
from reedrl.data.segments import SegmentPairs  # noqa: E402
from reedrl.human.config import HumanConfig  # noqa: E402
from reedrl.human.teacher import HumanTeacher  # noqa: E402
from reedrl.teachers.base import QueryContext, QueryTeacher  # noqa: E402

LENGTH = 5


def toy_buffer(episodes: int = 4, length: int = 20) -> ReplayBuffer:
    rng = np.random.default_rng(0)
    buffer = ReplayBuffer(2, 2, 1000, sim_state_dim=2)
    for _ in range(episodes):
        for t in range(length):
            obs = rng.uniform(-1, 1, 2).astype(np.float32)
            buffer.add(obs, rng.uniform(-1, 1, 2), float(-np.abs(obs).sum()), float(-np.abs(obs).sum()), obs, False,
                       t == length - 1, sim_state=obs.astype(np.float64))
    return buffer


def queries(buffer: ReplayBuffer, count: int, seed: int) -> SegmentPairs:
    rng = np.random.default_rng(seed)
    segments = buffer.sample_segments(2 * count, LENGTH, rng)
    return SegmentPairs(segments.subset(np.arange(count)), segments.subset(np.arange(count, 2 * count)))


def teacher(tmp_path: Path, mode: str) -> HumanTeacher:
    messages: list[str] = []
    human = HumanTeacher(HumanConfig(mode=mode, progress_every=0.2), tmp_path, "toy/point-reach", LENGTH, seed=0,
                         log=messages.append, start_server=False)
    human.messages = messages  # type: ignore[attr-defined]
    return human


def answer_all(human: HumanTeacher, choice: str = "left", limit: int | None = None) -> int:
    count = 0
    while (limit is None or count < limit) and (shown := human.store.next_query("tester")) is not None:
        human.store.answer(shown.query_id, "tester", choice, f"client-{shown.query_id}-{choice}")
        count += 1
    return count


def ask(human: HumanTeacher, pairs: SegmentPairs, session: int, buffer: ReplayBuffer, log: PreferenceDataset):
    """What the feedback session does with a QueryTeacher."""
    got, labels = human.label_queries(pairs, QueryContext(session, 100 * session, buffer, log))
    log.append(got, labels, step=100 * session, session=session, teacher=human.name)
    return got, labels


def test_the_human_teacher_is_a_query_teacher_and_rejects_reward_labelling(tmp_path: Path) -> None:
    human = teacher(tmp_path, "wait")
    assert isinstance(human, QueryTeacher) and human.costly
    with pytest.raises(TypeError):
        human.label(np.zeros((1, 3)), np.zeros((1, 3)))


def test_wait_mode_blocks_until_the_session_is_answered(tmp_path: Path) -> None:
    buffer, log = toy_buffer(), PreferenceDataset.in_memory(2, 2, LENGTH)
    human = teacher(tmp_path, "wait")
    asked = queries(buffer, 3, seed=1)
    answerer = threading.Timer(0.6, answer_all, args=(human, "right"))
    answerer.start()
    started = time.monotonic()
    got, labels = ask(human, asked, 0, buffer, log)
    assert time.monotonic() - started >= 0.5
    np.testing.assert_array_equal(got.first.start_indices, asked.first.start_indices)  # this session's queries, in order
    np.testing.assert_array_equal(got.first.obs, asked.first.obs)
    # "right" means the segment shown on the right; the recorded swap says which that was.
    swapped = [bool(human.store.query_row(i)["swapped"]) for i in (1, 2, 3)]
    assert labels.tolist() == [1.0 if s else 0.0 for s in swapped]
    assert any("waiting for 3 labels at http://127.0.0.1:8765/" in m for m in human.messages)
    # Stored with each query: its segments' simulator states, read from the buffer.
    np.testing.assert_array_equal(human.store.arrays(1)["physics_1"],
                                  buffer.segment_sim_states(asked.first.start_indices[:1], LENGTH)[0])


def test_async_mode_goes_on_and_picks_late_answers_up_at_the_next_session(tmp_path: Path) -> None:
    buffer, log = toy_buffer(), PreferenceDataset.in_memory(2, 2, LENGTH)
    human = teacher(tmp_path, "async")
    threading.Timer(0.3, answer_all, args=(human,)).start()
    got, _ = ask(human, queries(buffer, 2, seed=1), 0, buffer, log)  # the first session waits: no reward yet
    assert len(got) == 2
    started = time.monotonic()
    got, labels = ask(human, queries(buffer, 2, seed=2), 1, buffer, log)
    assert len(got) == 0 and len(labels) == 0 and time.monotonic() - started < 0.5  # posted, not waited for
    assert answer_all(human, "equal", limit=1) == 1
    late = human.store.answered()[-1]
    got, labels = ask(human, queries(buffer, 2, seed=3), 2, buffer, log)
    assert labels.tolist() == [0.5]  # session 1's late answer, appended at session 2
    assert int(got.first.start_indices[0]) == human.store.query_row(late)["start_1"]
    assert log.num_queries == 3 and log.session_labels(2).tolist() == [0.5]
    assert human.store.progress()["open"] == 3  # one of session 1's and both of session 2's still posted


def test_an_answer_the_log_lacks_is_returned_again_and_never_twice_once_logged(tmp_path: Path) -> None:
    # A trainer killed between taking answers from the store and appending them to the log
    # must find them again on resume; once in the log they are never returned again.
    buffer, log = toy_buffer(), PreferenceDataset.in_memory(2, 2, LENGTH)
    human = teacher(tmp_path, "async")
    asked = queries(buffer, 2, seed=1)
    threading.Timer(0.2, answer_all, args=(human,)).start()
    first, _ = human.label_queries(asked, QueryContext(0, 0, buffer, log))  # not appended: "killed"
    again, labels = human.label_queries(asked, QueryContext(0, 0, buffer, log))  # the resumed session
    np.testing.assert_array_equal(first.first.start_indices, again.first.start_indices)
    log.append(again, labels, step=0, session=0, teacher="human")
    third, _ = human.label_queries(asked, QueryContext(0, 0, buffer, log))
    assert len(third) == 0


def test_a_skip_reaches_the_log_as_nan(tmp_path: Path) -> None:
    buffer, log = toy_buffer(), PreferenceDataset.in_memory(2, 2, LENGTH)
    human = teacher(tmp_path, "wait")
    threading.Timer(0.2, answer_all, args=(human, "skip")).start()
    _, labels = ask(human, queries(buffer, 1, seed=1), 0, buffer, log)
    assert math.isnan(labels[0]) and log.num_queries == 1 and log.num_labelled == 0


def test_simulator_states_are_kept_only_when_asked_for_and_survive_a_checkpoint(tmp_path: Path) -> None:
    assert ReplayBuffer(2, 2, 10).sim_states is None
    buffer = toy_buffer(episodes=2)
    buffer.save(tmp_path / "buffer")
    loaded = ReplayBuffer.load(tmp_path / "buffer")
    np.testing.assert_array_equal(loaded.sim_states, buffer.sim_states)
    with pytest.raises(ValueError, match="sim_state"):
        buffer.add(np.zeros(2), np.zeros(2), 0.0, 0.0, np.zeros(2), False, False)


def test_wait_mode_gives_up_after_max_wait_and_takes_the_late_answers_later(tmp_path: Path) -> None:
    buffer, log = toy_buffer(), PreferenceDataset.in_memory(2, 2, LENGTH)
    messages: list[str] = []
    human = HumanTeacher(HumanConfig(max_wait=0.3), tmp_path, "toy/point-reach", LENGTH, seed=0, log=messages.append,
                         start_server=False)
    started = time.monotonic()
    got, _ = ask(human, queries(buffer, 2, seed=1), 0, buffer, log)
    assert len(got) == 0 and 0.3 <= time.monotonic() - started < 3
    assert any("0/2 labelled after human.max_wait=0.3 s" in m for m in messages)
    answer_all(human)
    threading.Timer(0.2, answer_all, args=(human,)).start()
    got, _ = ask(human, queries(buffer, 1, seed=2), 1, buffer, log)
    assert len(got) == 3 and log.num_queries == 3  # session 0's two late answers and session 1's


def test_an_exposed_host_gets_one_generated_token_kept_for_resumes(tmp_path: Path) -> None:
    def build() -> HumanTeacher:
        return HumanTeacher(HumanConfig(host="0.0.0.0"), tmp_path, "toy/point-reach", LENGTH, seed=0,
                            log=lambda message: None, start_server=False)

    first, again = build(), build()
    assert first.token and len(first.token) >= 24 and again.token == first.token
    assert (tmp_path / "human" / "token").stat().st_mode & 0o077 == 0  # owner only
    assert HumanTeacher(HumanConfig(), tmp_path / "local", "toy/point-reach", LENGTH, seed=0, log=print,
                        start_server=False).token is None  # loopback: no token


def test_surf_stored_segments_show_only_their_labelled_centre(tmp_path: Path) -> None:
    # SURF stores l + 2w steps and the teacher judges the centre l: so does the person.
    window, stored = 1, LENGTH + 2
    buffer = toy_buffer()
    log = PreferenceDataset.in_memory(2, 2, stored)
    rng = np.random.default_rng(3)
    segments = buffer.sample_segments(2, stored, rng)
    asked = SegmentPairs(segments.subset(np.arange(1)), segments.subset(np.arange(1, 2)))
    human = teacher(tmp_path, "wait")
    threading.Timer(0.3, answer_all, args=(human,)).start()
    human.label_queries(asked, QueryContext(0, 0, buffer, log, window))
    physics = human.store.arrays(1)["physics_1"]
    assert physics.shape[0] == LENGTH
    np.testing.assert_array_equal(physics, buffer.segment_sim_states(asked.first.start_indices + window, LENGTH)[0])


def test_every_preset_task_has_its_own_instruction_from_its_reward() -> None:
    """Issue 30: the page said "which of the two clips does it better?" for every task."""
    from reedrl.human.teacher import INSTRUCTIONS, default_instruction
    from reedrl.runs.presets import TASK_PRESETS

    assert set(INSTRUCTIONS) == set(TASK_PRESETS)
    assert "upright" in default_instruction("dmc/walker-walk") and "1 m/s" in default_instruction("dmc/walker-walk")
    assert "speed" in default_instruction("dmc/cheetah-run")
    assert "button" in default_instruction("metaworld/button-press-v3")
    assert "Hopper" in default_instruction("gym/Hopper-v5") and "forward speed" in default_instruction("gym/Hopper-v5").lower()
    generic = default_instruction("factory/mypkg.envs:make_env")
    assert generic.startswith("Task mypkg.envs:make_env: which of the two clips") and generic not in INSTRUCTIONS.values()


def test_an_exposed_trainer_prints_a_url_other_machines_open_and_an_ssh_hint_with_the_token(tmp_path: Path) -> None:
    """Issue 30: with human.host=0.0.0.0 the trainer printed http://0.0.0.0:PORT/?token=..., which
    no other machine opens, and its SSH hint dropped the token (401). It prints this machine's
    name (or human.public_url), and the hint keeps the token."""
    from reedrl.human.server import free_port, public_url

    for public in ("", "https://study.example.org/"):
        messages: list[str] = []
        port = free_port()
        config = HumanConfig(host="0.0.0.0", port=port, public_url=public)
        human = HumanTeacher(config, tmp_path / f"run{bool(public)}", "toy/point-reach", LENGTH, seed=0, log=messages.append)
        try:
            url = next(m for m in messages if m.startswith("label this run at ")).removeprefix("label this run at ")
            base = public or public_url("0.0.0.0", port)
            assert url == f"{base}?token={human.token}" and "0.0.0.0" not in url
            hint = next(m for m in messages if "ssh -L" in m)
            assert f"http://localhost:{port}/?token={human.token}" in hint
        finally:
            human.close()
