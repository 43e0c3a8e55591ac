"""Ensembles of MLPs evaluated as one batched matrix multiply per layer.

Twin SAC critics and the 3-member reward ensemble both use these: one ``baddbmm`` per
layer instead of a Python loop over members.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import nn


class EnsembleLinear(nn.Module):
    """``num_members`` independent linear layers.

    Input ``(E, B, in_features)`` -> output ``(E, B, out_features)``. Initialised like
    ``nn.Linear`` (Kaiming-uniform weights, uniform bias), each member independently.
    """

    def __init__(self, num_members: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.num_members, self.in_features, self.out_features = num_members, in_features, out_features
        self.weight = nn.Parameter(torch.empty(num_members, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(num_members, 1, out_features))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        bound = 1.0 / math.sqrt(self.in_features)
        # Same distribution as nn.Linear's default (kaiming_uniform with a=sqrt(5)).
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)

    def extra_repr(self) -> str:
        return f"members={self.num_members}, in={self.in_features}, out={self.out_features}"


class EnsembleMLP(nn.Module):
    """``num_members`` MLPs: ``hidden_layers`` x (Linear ``hidden_units``, activation), Linear out.

    Input ``(E, B, in)`` or ``(B, in)`` (broadcast to every member) -> ``(E, B, out)``.
    """

    def __init__(
        self,
        num_members: int,
        in_features: int,
        out_features: int,
        hidden_units: int,
        hidden_layers: int,
        activation: Callable[[], nn.Module] = nn.ReLU,
        output_activation: Callable[[], nn.Module] | None = None,
    ) -> None:
        super().__init__()
        self.num_members = num_members
        layers: list[nn.Module] = []
        width = in_features
        for _ in range(hidden_layers):
            layers += [EnsembleLinear(num_members, width, hidden_units), activation()]
            width = hidden_units
        layers.append(EnsembleLinear(num_members, width, out_features))
        if output_activation is not None:
            layers.append(output_activation())
        self.layers = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.num_members, -1, -1)
        assert x.dim() == 3 and x.shape[0] == self.num_members, f"bad ensemble input {tuple(x.shape)}"
        return self.layers(x)
