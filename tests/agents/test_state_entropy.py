import numpy as np
import pytest
import torch

from reedrl.agents import StateEntropyConfig, StateEntropyReward, knn_distance
from reedrl.errors import ConfigError


def brute_force(queries: np.ndarray, states: np.ndarray, rank: int) -> np.ndarray:
    """The rank-th smallest Euclidean distance per query, from the full distance matrix."""
    q, s = queries.astype(np.float64), states.astype(np.float64)
    dist = np.sqrt(((q[:, None, :] - s[None, :, :]) ** 2).sum(-1))
    return np.sort(dist, axis=1)[:, rank - 1]


@pytest.mark.parametrize(
    ("num_states", "chunk_size", "group_size"),
    [
        (10, 64, 8),  # N < chunk, N not a multiple of the group
        (64, 64, 8),  # exactly one chunk
        (200, 64, 8),  # N not a multiple of the chunk (last chunk 8 rows = one group)
        (203, 64, 8),  # ... and the last group partial
        (6, 64, 16),  # N == rank: a single, partial group
        (1000, 32, 32),  # one group per chunk
        (2000, 64, 4),  # 500 groups: two-stage selection through supergroups of 4 groups
        (1001, 40, 4),  # 251 groups: partial last group and partial last supergroup
    ],
)
def test_knn_matches_brute_force(num_states, chunk_size, group_size):
    rng = np.random.default_rng(num_states)
    states = rng.normal(loc=3.0, size=(num_states, 5)).astype(np.float32)
    queries_in = states[rng.choice(num_states, size=min(40, num_states), replace=False)]
    queries_out = rng.normal(loc=3.0, size=(17, 5)).astype(np.float32)
    for queries in (queries_in, queries_out):
        for rank in (1, 6):
            got = knn_distance(torch.from_numpy(queries), torch.from_numpy(states), rank, chunk_size, group_size)
            np.testing.assert_allclose(got.numpy(), brute_force(queries, states, rank), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("states_per_pass", [64, 100, 1000])
def test_knn_in_several_passes_matches_brute_force(states_per_pass):
    # 1003 states in passes of 64 (16 passes), 100 (rounded down to one 64-state chunk) and 1000
    # (a full pass of 960 and a partial one); groups of 4 so that supergroups are used too.
    rng = np.random.default_rng(states_per_pass)
    states = rng.normal(size=(1003, 3)).astype(np.float32)
    queries = np.concatenate([states[::50], rng.normal(size=(9, 3)).astype(np.float32)])
    for rank in (1, 6):
        got = knn_distance(torch.from_numpy(queries), torch.from_numpy(states), rank, 64, 4, states_per_pass=states_per_pass)
        np.testing.assert_allclose(got.numpy(), brute_force(queries, states, rank), rtol=1e-5, atol=1e-5)


def test_knn_with_duplicate_states_and_ties():
    # Many identical rows spread over different groups and chunks: the group pre-selection
    # must still find every tied neighbour.
    base = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]], dtype=np.float32)
    states = np.repeat(base, [3, 4, 50], axis=0)[np.random.default_rng(0).permutation(57)]
    queries = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.0]], dtype=np.float32)
    for rank in (1, 3, 4, 7, 8):
        for per_pass in (16, 65536):
            got = knn_distance(torch.from_numpy(queries), torch.from_numpy(states), rank, 16, 4, states_per_pass=per_pass)
            np.testing.assert_allclose(got.numpy(), brute_force(queries, states, rank), atol=1e-6)


def test_knn_hand_computed_1d():
    states = torch.tensor([[0.0], [1.0], [3.0], [6.0], [10.0]])
    queries = torch.tensor([[0.0], [6.0]])
    # query 0: distances 0,1,3,6,10; query 6: 0,3,4,5,6
    assert knn_distance(queries, states, 2).tolist() == [1.0, 3.0]
    assert knn_distance(queries, states, 4).tolist() == [6.0, 5.0]


def test_reward_is_distance_over_running_std_of_all_distances():
    rng = np.random.default_rng(3)
    states = rng.normal(size=(300, 4)).astype(np.float32)
    entropy = StateEntropyReward(k=5, chunk_size=64, group_size=8)
    seen = []
    for _ in range(3):
        batch = states[rng.choice(300, size=32, replace=False)]
        reward = entropy(torch.from_numpy(batch), torch.from_numpy(states))
        dist = brute_force(batch, states, rank=6)  # k=5 neighbours plus the zero self-distance
        seen.append(dist)
        # the std includes this batch (updated first, as B-Pref)
        expected = dist / np.concatenate(seen).std()
        assert reward.shape == (32, 1)
        np.testing.assert_allclose(reward.numpy()[:, 0], expected, rtol=1e-5)


def test_self_in_states_false_uses_kth_smallest():
    states = torch.tensor([[0.0], [1.0], [3.0], [6.0], [10.0]])
    excluding = StateEntropyReward(k=1, self_in_states=False)
    including = StateEntropyReward(k=1)
    q = torch.tensor([[2.0], [0.0]])
    # one batch: divided by the std of its own two distances
    d_ex = np.array([1.0, 0.0])
    d_in = np.array([1.0, 1.0])
    np.testing.assert_allclose(excluding(q, states).numpy()[:, 0], d_ex / d_ex.std(), rtol=1e-6)
    # equal distances: std 0 is floored by eps instead of dividing by zero
    np.testing.assert_allclose(including(q, states).numpy()[:, 0], d_in / 1e-8, rtol=1e-6)


def test_state_dict_roundtrip():
    rng = np.random.default_rng(4)
    states = torch.from_numpy(rng.normal(size=(100, 3)).astype(np.float32))
    a, b = StateEntropyReward(k=5), StateEntropyReward(k=5)
    a(states[:20], states)
    b.load_state_dict(a.state_dict())
    assert torch.equal(a(states[20:40], states), b(states[20:40], states))


def test_errors():
    with pytest.raises(ConfigError, match="state_entropy.k"):
        StateEntropyReward(k=0)
    with pytest.raises(ConfigError, match="multiple of group_size"):
        StateEntropyConfig(chunk_size=100, group_size=16)
    with pytest.raises(ValueError, match="at least rank=6 states"):
        StateEntropyReward(k=5)(torch.zeros(2, 3), torch.zeros(5, 3))
    with pytest.raises(ValueError, match=r"\(B, d\) and \(N, d\)"):
        knn_distance(torch.zeros(2, 3), torch.zeros(10, 4), 1)


def test_knn_exact_under_reduced_matmul_precision():
    # bf16 (AMX CPUs) / TF32 (CUDA) matmuls would make the group pre-selection approximate.
    rng = np.random.default_rng(5)
    states = rng.normal(size=(5000, 24)).astype(np.float32)
    queries = states[:64]
    previous = torch.get_float32_matmul_precision()
    torch.set_float32_matmul_precision("medium")
    try:
        got = knn_distance(torch.from_numpy(queries), torch.from_numpy(states), 6)
        assert torch.get_float32_matmul_precision() == "medium"  # restored
    finally:
        torch.set_float32_matmul_precision(previous)
    np.testing.assert_allclose(got.numpy(), brute_force(queries, states, 6), rtol=1e-5)
