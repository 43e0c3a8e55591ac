"""Query selection: which candidate segment pairs the teacher labels (SPEC.md "Query selection").

Adding a sampler = one new file in this package + one line in ``SAMPLERS``.
"""

from __future__ import annotations

from reedrl.errors import lookup
from reedrl.queries.base import PreferenceScorer, QuerySampler
from reedrl.queries.disagreement import DisagreementSampler
from reedrl.queries.entropy import EntropySampler
from reedrl.queries.kcenter import KCenterSampler
from reedrl.queries.kcenter_disagreement import KCenterDisagreementSampler
from reedrl.queries.kcenter_entropy import KCenterEntropySampler
from reedrl.queries.uniform import UniformSampler

SAMPLERS: dict[str, type[QuerySampler]] = {
    "uniform": UniformSampler,
    "disagreement": DisagreementSampler,
    "entropy": EntropySampler,
    "kcenter": KCenterSampler,
    "kcenter_disagreement": KCenterDisagreementSampler,
    "kcenter_entropy": KCenterEntropySampler,
}


def make_sampler(name: str, candidate_multiplier: int = 10) -> QuerySampler:
    """Build a registered sampler. ``candidate_multiplier``: B-Pref ``large_batch`` (10).

    Uniform accepts it but always reports 1 (it ranks nothing, so the loop draws exactly M).
    """
    return lookup(SAMPLERS, "sampler", name)(candidate_multiplier=candidate_multiplier)


__all__ = [
    "SAMPLERS",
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
