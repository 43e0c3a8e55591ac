"""Query selection: which candidate segment pairs the teacher labels (SPEC.md "Query selection").

Samplers are declared in the method registry (``reedrl.registry``, kind ``sampler``): reedrl's
in :mod:`reedrl.registry.builtin`, a plugin's with ``reedrl.register("sampler", NAME, build, ...)``.
"""

from __future__ import annotations

from reedrl import registry
from reedrl.queries.base import PreferenceScorer, QuerySampler
from reedrl.queries.disagreement import DisagreementSampler
from reedrl.queries.entropy import EntropySampler
from reedrl.queries.kcenter import KCenterSampler
from reedrl.queries.kcenter_disagreement import KCenterDisagreementSampler
from reedrl.queries.kcenter_entropy import KCenterEntropySampler
from reedrl.queries.uniform import UniformSampler


def make_sampler(name: str, candidate_multiplier: int = 10) -> QuerySampler:
    """Build a registered sampler. ``candidate_multiplier``: B-Pref ``large_batch`` (10).

    Uniform accepts it but always reports 1 (it ranks nothing, so the loop draws exactly M).
    """
    return registry.get("sampler", name).build(candidate_multiplier=candidate_multiplier)


__all__ = [
    "DisagreementSampler",
    "EntropySampler",
    "KCenterDisagreementSampler",
    "KCenterEntropySampler",
    "KCenterSampler",
    "PreferenceScorer",
    "QuerySampler",
    "UniformSampler",
    "make_sampler",
]
