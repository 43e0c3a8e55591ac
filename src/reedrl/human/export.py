"""Who answered each logged query, and how: per-query columns for ``reedrl preferences --export``.

Gold queries (``human.gold_per_session``) are left out of every export unless asked for
(``include_gold=True``, ``--include-gold``): they were never trained on, and a dataset of the
run's labels should not silently hold pairs chosen for their large return gap. Included, they
come with a boolean ``gold`` column.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from reedrl.data.preferences import EXPORT_META_KEYS, PreferenceDataset, write_npz
from reedrl.human.store import LabelStore


def _store_path(run_dir: Path) -> Path:
    return Path(run_dir) / "human" / "labels.sqlite"


def _store_dataset(store: LabelStore, query_ids: list[int],
                   like: PreferenceDataset | None = None) -> PreferenceDataset:
    """The queries ``query_ids`` of ``store`` as an in-memory dataset (labels from the people's
    answers), shaped like ``like`` when given (its rows are to be merged with it)."""
    first, _ = store.pair(query_ids[0])
    if like is not None:
        dataset = PreferenceDataset.in_memory(like.obs_dim, like.act_dim, like.segment_length, frame_shape=like.frame_shape)
    else:
        frames = None if first.first.frames is None else tuple(first.first.frames.shape[2:])
        dataset = PreferenceDataset.in_memory(first.first.obs.shape[2], first.first.actions.shape[2], first.first.length,
                                              frame_shape=frames)
    for query_id in query_ids:
        pair, _ = store.pair(query_id)
        row = store.query_row(query_id)
        dataset.append(pair, np.array([store.label(query_id)]), step=row["step"], session=row["session"], teacher="human")
    return dataset


def export_store(run_dir: Path, path: Path, include_gold: bool = False) -> int:
    """Every query of the run's labelling store that has an answer, as ``reedrl preferences
    --export`` writes a log (the same keys, labels from the people's answers) plus the
    :func:`answer_columns`: offline relabelling exported like synthetic labels. Gold queries
    only with ``include_gold`` (then with a boolean ``gold`` column). Returns the number of
    queries written."""
    store = LabelStore(_store_path(run_dir))
    try:
        answers = store.answers(include_gold=include_gold)
        answered = sorted({a["query"] for a in answers})
        if not answered:
            raise ValueError(f"{run_dir}: no answers to export")
        dataset = _store_dataset(store, answered)
        extra = _columns([[a for a in answers if a["query"] == query_id] for query_id in answered])
        if include_gold:
            extra["gold"] = np.array([bool(store.query_row(query_id)["gold"]) for query_id in answered], dtype=bool)
    finally:
        store.close()
    dataset.export_npz(path, extra=extra)
    return len(answered)


def export_log(run_dir: Path, dataset: PreferenceDataset, path: Path, include_gold: bool = False) -> int:
    """``reedrl preferences RUN --export``: the run's preference log ``dataset`` with its
    :func:`answer_columns`; ``include_gold``: followed by the store's answered gold queries
    (labels from their answers), and a boolean ``gold`` column. Returns the rows written."""
    extra = answer_columns(run_dir, dataset)
    if not include_gold:
        dataset.export_npz(path, extra=extra)
        return dataset.num_queries
    arrays = dataset.export_arrays({**extra, "gold": np.zeros(dataset.num_queries, dtype=bool)})
    if _store_path(run_dir).is_file():
        store = LabelStore(_store_path(run_dir))
        try:
            answers = [a for a in store.answers() if a["gold"]]
            gold = sorted({a["query"] for a in answers})
            if gold:
                rows = _store_dataset(store, gold, like=dataset)
                columns = _columns([[a for a in answers if a["query"] == query_id] for query_id in gold])
                more = rows.export_arrays({**columns, "gold": np.ones(len(gold), dtype=bool)})
                arrays = {key: value if key in EXPORT_META_KEYS else np.concatenate([value, more[key]])
                          for key, value in arrays.items()}
        finally:
            store.close()
    write_npz(path, arrays)
    return len(arrays["labels"])


def answer_columns(run_dir: Path, dataset: PreferenceDataset, include_gold: bool = False) -> dict[str, np.ndarray]:
    """Columns aligned with ``dataset``'s queries (empty without a labelling store):

    ``labellers`` (``;``-joined names, "" for a query no person answered), ``choices`` (the
    on-screen answers, ``;``-joined), ``first_shown_left`` (1, 0, or -1 when not a human
    query), ``answer_ms`` (mean time to answer, nan), ``answered_at`` (Unix time of the last
    answer, nan) and ``replays`` (summed). A row is matched to a stored query by its segments'
    start indices; gold queries only with ``include_gold`` (for a dataset holding them, then
    with a boolean ``gold`` column; a real query with the same start indices comes first)."""
    path = _store_path(run_dir)
    if not path.is_file():
        return {}
    store = LabelStore(path)
    try:
        answers = store.answers(include_gold=include_gold)
        starts_of = {}
        for query_id in {a["query"] for a in answers}:
            row = store.query_row(query_id)
            starts_of[query_id] = (row["start_1"], row["start_2"])
    finally:
        store.close()
    by_starts: dict[tuple[tuple[int, int], bool], list[dict[str, Any]]] = {}
    for answer in answers:
        by_starts.setdefault((starts_of[answer["query"]], answer["gold"]), []).append(answer)
    starts = [tuple(pair) for pair in dataset.start_index_pairs().tolist()]
    groups, gold = [], []
    for key in starts:
        given = by_starts.get((key, False))
        gold.append(given is None and (key, True) in by_starts)
        groups.append(given if given is not None else by_starts.get((key, True), []))
    columns = _columns(groups)
    if include_gold:
        columns["gold"] = np.array(gold, dtype=bool)
    return columns


def _columns(groups: list[list[dict[str, Any]]]) -> dict[str, np.ndarray]:
    """:func:`answer_columns` from each row's answers (:meth:`LabelStore.answers` rows)."""
    return {
        "labellers": np.array([";".join(a["labeller"] for a in given) for given in groups], dtype=str),
        "choices": np.array([";".join(a["choice"] for a in given) for given in groups], dtype=str),
        "first_shown_left": np.array([(0 if given[0]["swapped"] else 1) if given else -1 for given in groups], dtype=np.int64),
        "answer_ms": np.array([np.mean([a["ms"] for a in given if a["ms"] is not None] or [np.nan]) for given in groups]),
        "answered_at": np.array([max((a["answered_at"] for a in given), default=np.nan) for given in groups]),
        "replays": np.array([sum(a["replays"] for a in given) for given in groups], dtype=np.int64),
    }
