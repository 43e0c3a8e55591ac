"""Clips without waiting (issue 30): over a 10-query walker session answered at one answer per
2 s in Chromium, the next query's clips play within 0.5 s of each answer.

Before the render-ahead pool each clip was rendered on request (about 3 s a query, one clip
after the other, two queries ahead): the clips stayed black 3.4-6.2 s after each answer. The
same measurement as ``benchmarks/human_clips.py``, which records its figures in
``benchmarks/results/human_clip_latency.json``.
"""

from __future__ import annotations

from pathlib import Path

from benchmarks.human_clips import measure


def test_the_next_clips_play_within_half_a_second_of_each_answer(browser, tmp_path: Path) -> None:
    result = measure(browser, tmp_path, queries=10, answer_every=2.0)
    waits = result["wait_after_answer_ms"]
    assert len(waits) == 9, result
    assert result["median_wait_ms"] < 500 and result["max_wait_ms"] < 500, result
    assert all(result["currentTime_advancing"]), result
    # The stored time of an answer counts from both clips playing: about the 2 s the labeller
    # watched, never the wait for the clips.
    assert len(result["stored_answer_ms"]) == 10
    assert all(1500 <= ms <= 4000 for ms in result["stored_answer_ms"]), result
    assert all(ms is not None and ms >= 0 for ms in result["stored_wait_ms"]), result
