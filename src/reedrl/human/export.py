"""Who answered each logged query, and how: per-query columns for ``reedrl preferences --export``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reedrl.data.preferences import PreferenceDataset
from reedrl.human.store import LabelStore


def export_store(run_dir: Path, path: Path) -> int:
    """Every query of the run's labelling store that has an answer, as ``reedrl preferences
    --export`` writes a log (the same keys, labels from the people's answers) plus the
    :func:`answer_columns`: offline relabelling exported like synthetic labels. Returns the
    number of queries written."""
    store_path = Path(run_dir) / "human" / "labels.sqlite"
    store = LabelStore(store_path)
    answered = sorted({a["query"] for a in store.answers()})
    if not answered:
        raise ValueError(f"{run_dir}: no answers to export")
    first, _ = store.pair(answered[0])
    obs_dim, act_dim, length = first.first.obs.shape[2], first.first.actions.shape[2], first.first.length
    frames = None if first.first.frames is None else tuple(first.first.frames.shape[2:])
    dataset = PreferenceDataset.in_memory(obs_dim, act_dim, length, frame_shape=frames)
    for query_id in answered:
        pair, _ = store.pair(query_id)
        row = store.query_row(query_id)
        dataset.append(pair, np.array([store.label(query_id)]), step=row["step"], session=row["session"], teacher="human")
    store.close()
    dataset.export_npz(path, extra=answer_columns(run_dir, dataset))
    return len(answered)


def answer_columns(run_dir: Path, dataset: PreferenceDataset) -> dict[str, np.ndarray]:
    """Columns aligned with ``dataset``'s queries (empty without a labelling store):

    ``labellers`` (``;``-joined names, "" for a query no person answered), ``choices`` (the
    on-screen answers, ``;``-joined), ``first_shown_left`` (1, 0, or -1 when not a human
    query), ``answer_ms`` (mean time to answer, nan), ``answered_at`` (Unix time of the last
    answer, nan) and ``replays`` (summed)."""
    path = Path(run_dir) / "human" / "labels.sqlite"
    if not path.is_file():
        return {}
    store = LabelStore(path)
    by_starts: dict[tuple[int, int], list[dict]] = {}
    shown_left: dict[tuple[int, int], int] = {}
    for answer in store.answers():
        row = store.query_row(answer["query"])
        key = (row["start_1"], row["start_2"])
        by_starts.setdefault(key, []).append(answer)
        shown_left[key] = 0 if row["swapped"] else 1
    store.close()
    starts = [tuple(pair) for pair in dataset.start_index_pairs().tolist()]
    answers = [by_starts.get(key, []) for key in starts]
    return {
        "labellers": np.array([";".join(a["labeller"] for a in given) for given in answers], dtype=str),
        "choices": np.array([";".join(a["choice"] for a in given) for given in answers], dtype=str),
        "first_shown_left": np.array([shown_left.get(key, -1) for key in starts], dtype=np.int64),
        "answer_ms": np.array([np.mean([a["ms"] for a in given if a["ms"] is not None] or [np.nan]) for given in answers]),
        "answered_at": np.array([max((a["answered_at"] for a in given), default=np.nan) for given in answers]),
        "replays": np.array([sum(a["replays"] for a in given) for given in answers], dtype=np.int64),
    }
