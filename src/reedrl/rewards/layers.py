"""Pieces every member reward network is built from: seeded initialisation of an
:class:`~reedrl.nn.EnsembleLinear` and the row-sharded batched forward (the CPU fast path).

A module of its own so that the base network (:mod:`reedrl.rewards.ensemble`) and the SAF
network (:mod:`reedrl.rewards.saf`) share them without importing each other.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from reedrl.nn import EnsembleLinear


def reset_ensemble_linear_(layer: EnsembleLinear, generator: torch.Generator) -> None:
    """Re-draw ``layer`` like ``nn.Linear``'s default init (U(+-1/sqrt(in))), from ``generator``.

    Same distribution as :meth:`EnsembleLinear.reset_parameters`, but with an explicit
    generator so no global RNG is read or advanced.
    """
    bound = 1.0 / math.sqrt(layer.in_features)
    with torch.no_grad():
        layer.weight.uniform_(-bound, bound, generator=generator)
        layer.bias.uniform_(-bound, bound, generator=generator)


def row_shards(num_members: int, rows: int, device: torch.device) -> int:
    """Row shards per member that let the batched products split evenly over the CPU threads.

    A ``bmm`` over E=3 members on 2 threads runs at ~233 GFLOP/s against ~300 for one large
    matmul on the 2-core development CPU (one thread gets two members' products); as 6 shards
    it runs at ~300 again. Accelerators batch any count well: 1 there.
    """
    if device.type != "cpu":
        return 1
    threads = torch.get_num_threads()
    shards = threads // math.gcd(num_members, threads)
    if shards == 1 or rows % shards or rows // shards < 128:
        return 1
    return shards


def sharded_forward(layers: nn.Sequential, x: torch.Tensor, shards: int) -> torch.Tensor:
    """``layers(x)`` (EnsembleLinear and element-wise layers) for x ``(E, N, in)`` computed as
    ``E * shards`` members of ``N / shards`` rows.

    Member e's rows become virtual members ``e * shards ... e * shards + shards - 1``, each
    with (a repeated copy of) member e's weights; autograd sums the copies' gradients back.
    Same result as ``mlp(x)`` up to float rounding.
    """
    if shards == 1:
        return layers(x)
    num, rows, width = x.shape
    h = x.reshape(num * shards, rows // shards, width)
    for layer in layers:
        if isinstance(layer, EnsembleLinear):
            weight = layer.weight.repeat_interleave(shards, dim=0)
            bias = layer.bias.repeat_interleave(shards, dim=0)
            h = torch.baddbmm(bias, h, weight)
        else:
            h = layer(h)
    return h.reshape(num, rows, -1)
