import torch
from torch import nn

from reedrl.reed.spr import ImageSPRHeads, MemberBatchNorm, MemberLayerNorm


def test_member_batch_norm_equals_separate_layers():
    x = torch.randn(3, 16, 5, generator=torch.Generator().manual_seed(0))
    ours = MemberBatchNorm(3, 5).train()
    expected = torch.stack([nn.BatchNorm1d(5).train()(x[e]) for e in range(3)])
    torch.testing.assert_close(ours(x), expected)
    # running statistics are per member and feature
    torch.testing.assert_close(ours.norm.running_mean.view(3, 5), 0.1 * x.mean(dim=1))


def test_member_layer_norm_has_per_member_affine():
    norm = MemberLayerNorm(2, 4)
    with torch.no_grad():
        norm.weight[1] = 2.0
    x = torch.randn(2, 3, 4, generator=torch.Generator().manual_seed(1))
    out = norm(x)
    torch.testing.assert_close(out[0], nn.functional.layer_norm(x[0], (4,)))
    torch.testing.assert_close(out[1], 2.0 * nn.functional.layer_norm(x[1], (4,)))


def test_image_heads_shapes_members_independent_and_seeded():
    def heads(seed: int, prediction_head: bool = True) -> ImageSPRHeads:
        return ImageSPRHeads(3, 32, 20, prediction_head, torch.Generator().manual_seed(seed), comparison_units=16, comparison_hidden=24)

    a, b = heads(0), heads(0)
    z_sa = torch.randn(3, 8, 32, generator=torch.Generator().manual_seed(2))
    z_s = torch.randn(3, 8, 20, generator=torch.Generator().manual_seed(3))
    assert a.predict(z_sa).shape == (3, 8, 16) and a.project(z_s).shape == (3, 8, 16)
    torch.testing.assert_close(a.predict(z_sa), b.predict(z_sa))
    assert heads(0, prediction_head=False).predictor is None
    # changing member 0's input leaves members 1 and 2 untouched
    before = a.eval().predict(z_sa)
    z_sa2 = z_sa.clone()
    z_sa2[0] += 1.0
    after = a.predict(z_sa2)
    assert not torch.allclose(before[0], after[0])
    torch.testing.assert_close(before[1:], after[1:])
