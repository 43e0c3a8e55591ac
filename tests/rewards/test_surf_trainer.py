"""SURF's reward trainer on hand-built pairs: SURF's iteration count with no early stop, the
labelled batch of 128 (not M), its own pseudo-labels masking the unlabelled loss, and an exact
continuation after its state is restored."""

import dataclasses

import numpy as np
import pytest
import torch

from reedrl import registry
from reedrl.errors import ConfigError, UnknownNameError
from reedrl.rewards import RewardEnsemble, RewardModelConfig
from reedrl.rewards.surf import SURFConfig
from reedrl.rewards.trainers import SURFRewardTrainer, make_reward_trainer

OBS, ACT, L, W = 4, 2, 8, 2
S = L + 2 * W
WEIGHTS = np.array([1.0, -0.5, 0.8, 0.3])


def pairs(n: int, seed: int) -> tuple[np.ndarray, ...]:
    """Stored S-step pairs whose labels are the oracle's on the centre (reward linear in obs)."""
    rng = np.random.default_rng(seed)
    obs = [(rng.normal(size=(n, 1, OBS)) + 0.3 * rng.normal(size=(n, S, OBS))).astype(np.float32) for _ in range(2)]
    act = [rng.normal(size=(n, S, ACT)).astype(np.float32) for _ in range(2)]
    centre = [(o[:, W : S - W] @ WEIGHTS).sum(1) for o in obs]
    return obs[0], act[0], obs[1], act[1], (centre[0] > centre[1]).astype(np.float32)


def trainer(seed: int = 0, **surf: object) -> SURFRewardTrainer:
    config = RewardModelConfig(hidden_units=32)
    ensemble = RewardEnsemble(OBS, ACT, config, "cpu", torch.Generator().manual_seed(seed))
    settings = SURFConfig(**{"window": W, "crop_range": 2, "reward_update": 10, **surf})
    made = make_reward_trainer("surf", ensemble, config, np.random.default_rng(seed), surf=settings, segment_length=L)
    assert isinstance(made, SURFRewardTrainer)
    return made


def test_registry_names_and_unknown_trainer() -> None:
    assert registry.names("reward_trainer") == ("bt", "surf", "mrn")
    with pytest.raises(UnknownNameError, match="unknown reward_trainer 'nope'; valid choices: bt, mrn, surf"):
        make_reward_trainer("nope", None, RewardModelConfig(), np.random.default_rng(0))  # type: ignore[arg-type]


def test_iterations_follow_surfs_formula_without_early_stop() -> None:
    labelled, unlabelled = pairs(60, 0), pairs(200, 1)[:4]
    metrics = trainer(reward_update=10).train(*labelled, batch_size=5, unlabelled=unlabelled)
    # ceil(10 * 60 / 128) = 5 iterations even though the easy problem is learnt (no 0.97 stop)
    assert metrics["surf/iterations"] == 5
    assert metrics["reward/num_pairs"] == 60 and metrics["surf/unlabelled_pairs"] == 200
    # batch_size (M) is ignored: each iteration sees min(128, 60) = 60 labelled pairs
    assert metrics["reward/epochs"] == 5


def test_labelled_minibatches_walk_each_members_own_permutation() -> None:
    surf = trainer(labelled_batch=16)
    seen = [surf._next_indices("labelled", 40, 16) for _ in range(3)]  # 16 + 16 + 8 (a short tail)
    assert [s.shape for s in seen] == [(3, 16), (3, 16), (3, 8)]
    walked = np.concatenate(seen, axis=1)
    for member in walked:
        np.testing.assert_array_equal(np.sort(member), np.arange(40))  # each member sees every pair once
    assert not np.array_equal(walked[0], walked[1])  # in its own order
    assert surf._next_indices("labelled", 40, 16).shape == (3, 16)  # redrawn once it ran out


def test_learns_the_centre_preference_from_crops() -> None:
    surf = trainer(reward_update=300)
    train, held_out = pairs(100, 2), pairs(300, 3)
    before = surf._centre_accuracy(surf._device_pairs(*held_out[:4]), torch.as_tensor(held_out[4]))
    surf.train(*train, unlabelled=pairs(200, 4)[:4])
    after = surf._centre_accuracy(surf._device_pairs(*held_out[:4]), torch.as_tensor(held_out[4]))
    assert after > 0.85 and after > before + 0.2, (before, after)


@pytest.mark.parametrize("tau,kept", [(0.0, 1.0), (1.0, 0.0)])
def test_threshold_masks_the_unlabelled_loss(tau: float, kept: float) -> None:
    """tau 0 keeps every pseudo-label; tau 1 keeps none (max p < 1 in float32 for these returns),
    so the unlabelled loss is zero and the update is the supervised one."""
    metrics = trainer(tau=tau).train(*pairs(30, 5), unlabelled=pairs(50, 6)[:4])
    assert metrics["surf/pseudo_kept"] == pytest.approx(kept)
    if kept == 0.0:
        assert metrics["surf/unlabelled_loss"] == 0.0
    else:
        assert metrics["surf/unlabelled_loss"] > 0.0


def test_restored_state_continues_exactly() -> None:
    labelled, unlabelled = pairs(40, 7), pairs(80, 8)[:4]
    a = trainer(seed=3)
    a.train(*labelled, unlabelled=unlabelled)
    b = trainer(seed=99)
    b.ensemble.load_state_dict(a.ensemble.state_dict())
    b.load_state_dict(a.state_dict())
    assert a.train(*labelled, unlabelled=unlabelled) == b.train(*labelled, unlabelled=unlabelled)
    for p, q in zip(a.ensemble.parameters(), b.ensemble.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_segments_of_the_wrong_length_and_bad_labels_are_refused() -> None:
    obs_1, act_1, obs_2, act_2, labels = pairs(10, 9)
    with pytest.raises(ConfigError, match="l \\+ 2 \\* surf.window = 12 steps, got 8"):
        trainer().train(obs_1[:, :L], act_1[:, :L], obs_2[:, :L], act_2[:, :L], labels)
    with pytest.raises(ConfigError, match="labels"):
        trainer().train(obs_1, act_1, obs_2, act_2, np.full(10, np.nan, np.float32))


def trained(surf: SURFRewardTrainer) -> tuple[dict[str, float], list[torch.Tensor], int]:
    """One update on fixed labelled and unlabelled pairs: its metrics, the parameters after it
    and the trainer's next draw."""
    metrics = surf.train(*pairs(60, 9), unlabelled=pairs(200, 10)[:4])
    return metrics, [p.detach().clone() for p in surf.ensemble.parameters()], int(surf.rng.integers(1 << 30))


def assert_same_update(one: tuple, other: tuple) -> None:
    """The same draws, losses, kept shares and parameters up to float summation order."""
    (metrics, params, draw), (other_metrics, other_params, other_draw) = one, other
    assert draw == other_draw  # the crop and shuffle draws did not change
    assert metrics.keys() == other_metrics.keys()
    for key, value in other_metrics.items():
        assert metrics[key] == pytest.approx(value, rel=1e-4, abs=1e-6), key
    assert 0.0 < other_metrics["surf/pseudo_kept"] < 1.0  # both masked and kept pairs
    for p, q in zip(params, other_params, strict=True):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-5)


def surf_with(micro: int, **surf: object) -> SURFRewardTrainer:
    """A trainer with a labelled batch (40) and an unlabelled one (80 x mu) that small
    micro-batches do not divide, and a threshold that keeps some pseudo-labels."""
    made = trainer(seed=4, labelled_batch=40, mu=2, tau=0.55, **surf)
    made.config = dataclasses.replace(made.config, micro_batch_size=micro)
    return made


@pytest.mark.parametrize("micro", [1, 8, 37])
def test_micro_batches_give_the_whole_batch_update(micro: int) -> None:
    """Pairs per forward/backward (reward.micro_batch_size) are engineering only: the same
    update as one pass over the whole batch."""
    assert_same_update(trained(surf_with(micro)), trained(surf_with(10_000)))


@pytest.mark.parametrize("micro", [3, 10_000])
def test_the_needed_rows_give_the_reference_update_with_fewer_rows(micro: int) -> None:
    """surf.rows=needed (r_hat on the crops with gradient, the rest of the centre without) is
    the reference's update (r_hat on every stored step, surf.rows=stored), from fewer rows."""
    results, rows_computed = [], []
    for rows in ("needed", "stored"):
        surf = surf_with(micro, rows=rows)
        counted: list[int] = []
        forward = surf.ensemble.members_forward

        def counting(obs, actions, forward=forward, counted=counted):
            counted.append(obs.shape[0] * obs.shape[1])
            return forward(obs, actions)

        surf.ensemble.members_forward = counting  # type: ignore[method-assign]
        results.append(trained(surf))
        rows_computed.append(sum(counted))
    assert_same_update(*results)
    # Crops of 6-10 of the 12 stored steps (mean 8) and the centre's 8: well under the 12 per segment.
    assert rows_computed[0] < 0.85 * rows_computed[1], rows_computed


def test_surf_rows_must_be_a_known_choice() -> None:
    with pytest.raises(ConfigError, match="surf.rows: expected one of needed, stored"):
        SURFConfig(rows="all")


def test_labelled_and_unlabelled_logits_are_sums_over_their_crops_only() -> None:
    # The cropped logits of both kinds of pair: a per-step reward that is large outside a crop
    # would change an uncropped sum, so each logit must equal the member's rewards summed over
    # its own crop, with the crop's length in [l - c, l + c] and shorter than the stored S.
    # The reference path (surf.rows=stored), which the default is held equal to above.
    surf = trainer(rows="stored")
    labelled, unlabelled = pairs(20, 0), pairs(40, 1)
    device_labelled, device_pool = surf._device_pairs(*labelled[:4]), surf._device_pairs(*unlabelled[:4])
    calls = []
    original = surf._cropped_logits

    def spy(pairs_, index, masks):
        logits, (r1, r2) = original(pairs_, index, masks)
        calls.append((pairs_ is device_pool, masks, logits.detach(), r1.detach(), r2.detach()))
        return logits, (r1, r2)

    surf._cropped_logits = spy  # type: ignore[method-assign]
    surf.iteration(device_labelled, torch.as_tensor(labelled[4]), device_pool)
    assert {kind for kind, *_ in calls} == {False, True}  # labelled and unlabelled micro-batches
    for _, masks, logits, r1, r2 in calls:
        for side, (mask, rewards) in enumerate(zip(masks, (r1, r2), strict=True)):
            lengths = mask.sum(-1)
            assert lengths.min() >= L - 2 and lengths.max() <= L + 2 and lengths.max() < S
            torch.testing.assert_close(logits[..., side], (rewards * mask).sum(-1))
            assert not torch.allclose(logits[..., side], rewards.sum(-1))  # the crop matters here
        torch.testing.assert_close(masks[0].sum(-1), masks[1].sum(-1))  # one length per pair
