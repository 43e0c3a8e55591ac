"""reedrl's own methods, each declared once with its citation (:mod:`reedrl.registry`).

Imported by the registry the first time it is read; builders are lazy so that reading the
registry (``--help``, config checks) loads no model code.
"""

from __future__ import annotations

import functools

from reedrl.registry import lazy, register

# ---------------------------------------------------------------------- algorithms (--algo)
_ALL_LOOPS = ("sac", "pebble", "ppo", "prefppo")
register("algo", "sac", description="SAC on the ground-truth reward (the normalised-return reference)",
         citation="Haarnoja et al. 2018; paper Table 3", loops=_ALL_LOOPS, section="sac")
register("algo", "pebble", description="PEBBLE: SAC with a reward learned from preferences",
         citation="Lee et al. 2021 (PEBBLE), Alg. 2; paper Alg. 1; B-Pref", loops=_ALL_LOOPS, section="pebble")
register("algo", "ppo", description="PPO on the ground-truth reward (PrefPPO's reference)",
         citation="Schulman et al. 2017; paper Table 3 (PPO column)", loops=_ALL_LOOPS, section="ppo")
register("algo", "prefppo", description="PrefPPO: PPO with a reward learned from preferences",
         citation="Lee et al. 2021 (B-Pref), train_PrefPPO.py; paper Table 3/4", loops=_ALL_LOOPS, section="prefppo",
         observations=("state",),
         observations_reason="image rewards are PEBBLE's only (the paper evaluates them on PEBBLE); use --algo pebble")

# ---------------------------------------------------------------------- auxiliary tasks (--aux)
_LEARNS = "it trains the learned reward"
register("aux", "none", description="no auxiliary task (PEBBLE's reward model)", loops=_ALL_LOOPS)
for objective in ("distillation", "contrastive"):
    register("aux", f"reed-{objective}",
             description=f"REED with the {objective} SPR objective (self-predictive representations)",
             citation="paper Sec. 4, Tables 5-6", section="reed", loops_reason=_LEARNS,
             report_name=f"REED ({objective})", prefppo_report_name=f"{objective} REED",
             build=functools.partial(lazy("reedrl.reed.task", "build_reed_hook"), task="spr", objective=objective),
             extra={"task": "spr", "objective": objective, "network": "saf"})
for objective in ("distillation", "contrastive"):
    register("aux", f"image-aug-{objective}",
             description=f"the image-augmentation SSL ablation, {objective} objective",
             citation='paper App. "Image Aug. Task Details", table T-ImgAug', section="reed", loops_reason=_LEARNS,
             observations=("pixels",), observations_reason="it augments image frames",
             report_name=f"Image aug. ({objective})", prefppo_report_name=f"{objective} image aug.",
             build=functools.partial(lazy("reedrl.reed.task", "build_reed_hook"), task="image-aug", objective=objective),
             extra={"task": "image-aug", "objective": objective, "network": "saf"})

# ---------------------------------------------------------------------- bonuses (--bonus)
register("bonus", "none", description="no exploration bonus", loops=_ALL_LOOPS)
register("bonus", "rune", description="RUNE: the reward ensemble's std, weighted by a decaying beta_t",
         citation="Liang et al. 2022 (RUNE); SPEC.md Baselines; BASELINES.md section 3", section="rune",
         loops_reason="it scores the learned reward's ensemble", report_name="RUNE",
         build=lazy("reedrl.rewards.rune", "RuneBonus"))

# ---------------------------------------------------------------------- reward trainers (--reward-trainer)
register("reward_trainer", "bt", description="PEBBLE's Bradley-Terry training (B-Pref)",
         citation="Lee et al. 2021 (B-Pref); SPEC.md", loops=_ALL_LOOPS,
         build=lazy("reedrl.rewards.trainers", "build_bradley_terry"))
register("reward_trainer", "surf", description="SURF: semi-supervised pseudo-labels on temporal crops",
         citation="Park et al. 2022 (SURF); BASELINES.md section 1", section="surf", report_name="SURF",
         loops_reason="it trains the learned reward", build=lazy("reedrl.rewards.trainers", "build_surf"),
         extra={"stores_crops": True})
register("reward_trainer", "mrn", description="MRN: Bradley-Terry plus a bilevel step through SAC's critic",
         citation="Liu et al. 2022 (MRN); BASELINES.md section 2", section="mrn", report_name="MRN",
         loops=("pebble",), loops_reason="its bilevel step differentiates SAC's critic update",
         observations=("state",),
         observations_reason="its bilevel step scores SAC's replay batch with r_hat, and that batch holds states, not frames",
         build=lazy("reedrl.rewards.trainers", "build_bradley_terry"))

# ---------------------------------------------------------------------- reward networks (--reward-net)
register("reward_network", "base", description="PEBBLE's MLP on concat(s, a)", citation="paper Table 6; B-Pref",
         loops=_ALL_LOOPS)
register("reward_network", "saf", description="the SAF network: state and action encoders (REED and pixels imply it)",
         citation="paper Sec. 4, Table 6", loops=_ALL_LOOPS, report_name="SAF")

# ---------------------------------------------------------------------- query samplers (--sampler)
_SAMPLERS = {
    "uniform": ("UniformSampler", "uniform over candidate pairs (feed_type 0)"),
    "disagreement": ("DisagreementSampler", "the ensemble's largest disagreement (feed_type 1)"),
    "entropy": ("EntropySampler", "the most uncertain predicted preference (feed_type 2)"),
    "kcenter": ("KCenterSampler", "greedy k-center coverage of segment states (feed_type 3)"),
    "kcenter_disagreement": ("KCenterDisagreementSampler", "k-center over the top half by disagreement (feed_type 4)"),
    "kcenter_entropy": ("KCenterEntropySampler", "k-center over the top half by entropy (feed_type 5)"),
}
for _name, (_class, _description) in _SAMPLERS.items():
    register("sampler", _name, description=_description, citation="B-Pref (Lee et al. 2021); SPEC.md Query selection",
             build=lazy("reedrl.queries", _class))

# ---------------------------------------------------------------------- teachers (--teacher)
_TEACHERS = {
    "oracle": "the ground truth: the larger return wins",
    "mistake": "the oracle with 10% of labels flipped (eps_mistake 0.1)",
    "noisy": "Bradley-Terry sampling with beta 1",
    "skip": "skips 10% of queries (eps_skip 0.1)",
    "myopic": "discounts earlier steps (gamma 0.9)",
    "equal": "labels 10% of queries equal (eps_equal 0.1)",
}
for _name, _description in _TEACHERS.items():
    register("teacher", _name, description=_description, citation="B-Pref (Lee et al. 2021); SPEC.md Presets",
             build=functools.partial(lazy("reedrl.teachers", "make_teacher"), _name))
register("teacher", "human", description="a person labels in the browser (--set human.mode=async, human.port=...)",
         citation="HUMAN.md")
