"""PEBBLE's unsupervised intrinsic reward: a particle-based state-entropy estimate.

r_int(s) = ||s - s^(k)|| / running_std, where s^(k) is the k-th nearest neighbour of s among
the buffered states (PEBBLE Sec. 4.1, k = 5 per SPEC.md "PEBBLE (SAC)"). In B-Pref
(``utils.compute_state_entropy``) the query batch is itself drawn from the buffer, so the
smallest distance is the zero self-distance and it takes ``kthvalue(k + 1)``; we do the same
(``self_in_states=True``). B-Pref's running std is buggy (SPEC.md); ours is exact.

Speed: B-Pref builds the full B x N distance matrix (``torch.norm`` of B x chunk x d
differences, concatenated) before ``kthvalue``. Here the buffer is scanned in chunks with one matmul each; per chunk
only the minimum over each group of ``group_size`` consecutive states is kept. The r
nearest states of a query lie in at most r groups, and those groups are among the r with
the smallest minima, so the exact distances are recomputed only for r * group_size
candidates per query; the groups themselves are chosen the same way through supergroups of
group_size groups, in passes of 128k states that bound the memory. A top-k over all B x N
distances costs several times the matmul on CPU; a group minimum is one streaming pass.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

import torch

from reedrl.errors import ConfigError
from reedrl.utils.running_stats import RunningMeanStd


@dataclass(frozen=True)
class StateEntropyConfig:
    """Settings of the k-NN state-entropy reward."""

    k: int = 5
    """Neighbour rank (SPEC.md "PEBBLE (SAC)" / B-Pref ``K=5``)."""
    self_in_states: bool = True
    """Every query is also a row of ``states`` (B-Pref draws the batch from the buffer it
    searches), so the zero self-distance is skipped: the (k+1)-th smallest distance is used."""
    chunk_size: int = 1024
    """Buffered states per distance matmul; 1024 x B = 1024 floats stays in a core's L2 (ours)."""
    group_size: int = 16
    """States per group-minimum in the candidate pre-selection (speed only; ours)."""
    eps: float = 1e-8
    """Floor on the running std, so identical states early on do not divide by zero (ours)."""

    def __post_init__(self) -> None:
        for name in ("k", "chunk_size", "group_size"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"state_entropy.{name} must be a positive integer, got {value!r}")
        if self.chunk_size % self.group_size:
            raise ConfigError(
                f"state_entropy.chunk_size ({self.chunk_size}) must be a multiple of group_size ({self.group_size})"
            )
        if not self.eps >= 0:
            raise ConfigError(f"state_entropy.eps must be >= 0, got {self.eps}")

    @property
    def rank(self) -> int:
        """Which smallest distance (1-based) among ``states`` is the k-NN distance."""
        return self.k + 1 if self.self_in_states else self.k


@contextlib.contextmanager
def _full_precision_matmul() -> Iterator[None]:
    """fp32 matmuls inside, whatever ``torch.set_float32_matmul_precision`` says outside.

    With "medium"/"high" (bf16 on AMX CPUs, TF32 on CUDA) the group pre-selection picks wrong
    groups now and then (measured: up to 0.3% error in the k-NN distance); the selection
    matmul is a small part of an unsupervised update, so exactness wins.
    """
    previous = torch.get_float32_matmul_precision()
    if previous == "highest":
        yield
        return
    torch.set_float32_matmul_precision("highest")
    try:
        yield
    finally:
        torch.set_float32_matmul_precision(previous)


@torch.no_grad()
@_full_precision_matmul()
def knn_distance(
    queries: torch.Tensor,
    states: torch.Tensor,
    rank: int,
    chunk_size: int = 1024,
    group_size: int = 16,
    *,
    states_per_pass: int = 131072,
) -> torch.Tensor:
    """Euclidean distance from each query to its ``rank``-th closest row of ``states``.

    queries ``(B, d)``, states ``(N, d)`` with ``N >= rank`` -> ``(B,)``, dtype of ``queries``.
    Equal to ``sort(cdist(queries, states), dim=1)[:, rank - 1]``. Working memory besides a
    centred copy of ``states``: one ``(chunk_size, B)`` distance block and the group minima of
    one pass of ``states_per_pass`` states, ``(states_per_pass / group_size, B)``.
    """
    if queries.dim() != 2 or states.dim() != 2 or queries.shape[1] != states.shape[1]:
        raise ValueError(f"knn_distance needs (B, d) and (N, d), got {tuple(queries.shape)} and {tuple(states.shape)}")
    num_states = states.shape[0]
    if num_states < rank:
        raise ValueError(f"knn_distance needs at least rank={rank} states, got {num_states}")
    if chunk_size % group_size:
        raise ValueError(f"chunk_size ({chunk_size}) must be a multiple of group_size ({group_size})")
    batch, device, dtype = queries.shape[0], queries.device, queries.dtype
    g, d = group_size, queries.shape[1]
    num_groups = -(-num_states // g)
    pass_size = max(1, states_per_pass // chunk_size) * chunk_size  # whole chunks, hence whole groups
    num_passes = -(-num_states // pass_size)

    # Rows [s - c, ||s - c||^2], padded to whole groups with [0, +inf] rows (never nearest).
    # Centring on the query mean c keeps the expanded distance below small near the queries,
    # limiting fp32 cancellation; the returned distances are recomputed exactly anyway.
    centre = queries.mean(dim=0)
    states_aug = torch.empty(num_groups * g, d + 1, device=device, dtype=dtype)
    centred = states_aug[:, :d]
    torch.sub(states.to(device=device, dtype=dtype), centre, out=centred[:num_states])
    centred[num_states:] = 0.0
    states_aug[:, d] = torch.linalg.vector_norm(centred, dim=1).square_()
    states_aug[num_states:, d] = float("inf")
    queries_c = queries - centre
    # [s, ||s||^2] . [-2 q, 1] = ||s - q||^2 - ||q||^2: one matmul per chunk, no bias copy;
    # ||q||^2 is constant per query and cannot change its ranking, so it is left out.
    queries_aug = torch.cat([-2.0 * queries_c, torch.ones(batch, 1, device=device, dtype=dtype)], dim=1).T.contiguous()

    group_min = torch.empty(min(num_groups, pass_size // g), batch, device=device, dtype=dtype)
    block = torch.empty(min(chunk_size, num_groups * g), batch, device=device, dtype=dtype)
    best_groups, best_mins = [], []  # per pass: (B, <=rank) global group indices and their minima
    for pass_start in range(0, num_groups * g, pass_size):
        pass_end = min(pass_start + pass_size, num_groups * g)
        # Level 1: minimum of every group of g consecutive states, per query. Layout (states,
        # queries): the reduction runs over a non-inner dimension and vectorises along queries.
        for start in range(pass_start, pass_end, chunk_size):
            rows = min(chunk_size, pass_end - start)  # a multiple of g
            partial = torch.mm(states_aug[start : start + rows], queries_aug, out=block[:rows])  # (rows, B)
            first = (start - pass_start) // g
            torch.amin(partial.view(-1, g, batch), dim=1, out=group_min[first : first + rows // g])
        # The rank nearest states lie in at most `rank` groups, which are among the `rank`
        # groups with the smallest minima (ties included: those groups' minima are the rank
        # smallest as a multiset). The same holds per pass and, inside, per supergroup.
        pass_min = group_min[: (pass_end - pass_start) // g]
        local = _smallest_blocks(pass_min, rank, g)  # (B, <=rank)
        best_groups.append(local + pass_start // g)
        if num_passes > 1:
            best_mins.append(pass_min.gather(0, local.T).T)
    groups = best_groups[0]
    if num_passes > 1:  # merge the passes' winners
        all_groups, all_mins = torch.cat(best_groups, dim=1), torch.cat(best_mins, dim=1)
        groups = all_groups.gather(1, all_mins.topk(min(rank, all_mins.shape[1]), dim=1, largest=False).indices)

    # Exact distances to the candidates' states: whole groups copied as contiguous blocks.
    num_candidates = groups.shape[1] * g
    candidates = states_aug.view(num_groups, g * (d + 1)).index_select(0, groups.reshape(-1))
    candidates = candidates.view(batch, num_candidates, d + 1)[..., :d]
    distance = torch.linalg.vector_norm(candidates - queries_c.unsqueeze(1), dim=-1)  # (B, r * g)
    if num_groups * g > num_states:  # padding rows sit at the origin: exclude them
        index = (groups.unsqueeze(-1) * g + torch.arange(g, device=device)).reshape(batch, -1)
        distance.masked_fill_(index >= num_states, float("inf"))
    return distance.kthvalue(rank, dim=1).values


def _smallest_blocks(values: torch.Tensor, count: int, block: int) -> torch.Tensor:
    """Indices ``(B, <=count)`` of the ``count`` smallest rows of ``values (G, B)``, per column.

    Two-stage: minima of row blocks of size ``block``, the ``count`` smallest blocks, then the
    ``count`` smallest rows within them (exact by the same argument as the group minima).
    """
    num_rows, batch = values.shape
    if num_rows <= count:
        return torch.arange(num_rows, device=values.device).expand(batch, num_rows)
    if num_rows <= count * block:  # small: one top-k over all rows
        return values.T.topk(count, dim=1, largest=False, sorted=False).indices
    full = num_rows // block * block
    block_min = values[:full].view(full // block, block, batch).amin(dim=1)  # (G // block, B)
    if full < num_rows:  # a partial last block, reduced on its own (no padded copy of values)
        block_min = torch.cat([block_min, values[full:].amin(dim=0, keepdim=True)])
    blocks = block_min.T.topk(count, dim=1, largest=False, sorted=False).indices  # (B, count)
    rows = (blocks.unsqueeze(-1) * block + torch.arange(block, device=values.device)).reshape(batch, -1)
    past_end = rows >= num_rows  # only in the partial last block
    row_values = values.gather(0, rows.clamp(max=num_rows - 1).T).T.masked_fill_(past_end, float("inf"))
    chosen = row_values.topk(count, dim=1, largest=False, sorted=False).indices  # (B, count)
    return rows.gather(1, chosen)


class StateEntropyReward:
    """``entropy(next_obs (B, d), states (N, d)) -> (B, 1)``: k-NN distance / running std.

    The running std is updated with the batch's distances *before* normalising (B-Pref order).
    Stateful (the running statistics): save it with ``state_dict``.

    Which rows to pass: B-Pref's ``update_state_ent`` rewards the batch's *current* ``obs``
    (``compute_state_entropy(obs, full_obs)``), which are rows of ``states`` by construction,
    matching ``self_in_states=True``. A ``next_obs`` that ends an episode is not a buffered
    obs, so for it the zero self-distance is missing and the (k+1)-th neighbour is used.
    """

    def __init__(
        self,
        k: int = 5,
        device: torch.device | str = "cpu",
        *,
        self_in_states: bool = True,
        chunk_size: int = 1024,
        group_size: int = 16,
        eps: float = 1e-8,
    ) -> None:
        self.config = StateEntropyConfig(
            k=k, self_in_states=self_in_states, chunk_size=chunk_size, group_size=group_size, eps=eps
        )
        self.device = torch.device(device)
        self.stats = RunningMeanStd(shape=(), device=self.device)

    @classmethod
    def from_config(cls, config: StateEntropyConfig, device: torch.device | str = "cpu") -> StateEntropyReward:
        return cls(
            config.k,
            device,
            self_in_states=config.self_in_states,
            chunk_size=config.chunk_size,
            group_size=config.group_size,
            eps=config.eps,
        )

    def __call__(self, next_obs: torch.Tensor, states: torch.Tensor) -> torch.Tensor:
        """next_obs ``(B, d)`` (the states to reward), states ``(N, d)`` (the buffer) -> ``(B, 1)``."""
        next_obs = next_obs.to(self.device)
        c = self.config
        distance = knn_distance(next_obs, states, c.rank, c.chunk_size, c.group_size)  # (B,)
        self.stats.update(distance)
        std = self.stats.std.clamp_min(c.eps).to(distance.dtype)
        return (distance / std).unsqueeze(1)

    def state_dict(self) -> dict[str, object]:
        return {"stats": self.stats.state_dict()}

    def load_state_dict(self, state: dict[str, object]) -> None:
        stats = state["stats"]
        assert isinstance(stats, dict)
        self.stats.load_state_dict(stats)
