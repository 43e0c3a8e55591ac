"""K-center + entropy: top half of candidates by mean entropy, then k-center (B-Pref feed_type 5)."""

from __future__ import annotations

from reedrl.queries.entropy import entropy_scores
from reedrl.queries.uncertainty import UncertaintySampler


class KCenterEntropySampler(UncertaintySampler):
    """Keeps the higher-entropy half of the candidates, then covers it with k-center."""

    score = staticmethod(entropy_scores)
    covers_top_half = True
