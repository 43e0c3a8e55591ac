"""K-center + disagreement: top half of candidates by disagreement, then k-center (B-Pref feed_type 4)."""

from __future__ import annotations

from reedrl.queries.disagreement import disagreement_scores
from reedrl.queries.uncertainty import UncertaintySampler


class KCenterDisagreementSampler(UncertaintySampler):
    """Keeps the more disagreed half of the candidates, then covers it with k-center."""

    score = staticmethod(disagreement_scores)
    covers_top_half = True
