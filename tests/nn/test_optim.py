"""The fast optimiser implementations against torch's reference (for-loop) ones."""

import pytest
import torch

from reedrl.nn import optim


def _params(seed: int) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    shapes = [(256, 24), (256,), (256, 256), (256,), (6, 256), (6,), (1,)]
    return [torch.randn(s, generator=g).requires_grad_() for s in shapes]


def _run(make, steps: int = 25) -> list[torch.Tensor]:
    params = _params(0)
    opt = make(params)
    g = torch.Generator().manual_seed(1)
    for _ in range(steps):
        for p in params:
            # Gradients over five orders of magnitude, as in a network's layers.
            p.grad = torch.randn(p.shape, generator=g) * 10.0 ** torch.randint(-4, 1, (), generator=g).item()
        opt.step()
    return [p.detach() for p in params]


@pytest.mark.parametrize("implementation", ["fastest", "foreach"])
def test_adam_implementations_match_the_reference(implementation):
    kwargs = dict(lr=3e-4, betas=(0.9, 0.999), eps=1e-5, weight_decay=1e-2)
    fast = _run(lambda p: optim.adam(p, implementation=implementation, **kwargs))
    reference = _run(lambda p: optim.adam(p, implementation="for-loop", **kwargs))
    start = _params(0)
    for f, r, s in zip(fast, reference, start, strict=True):
        torch.testing.assert_close(f, r, rtol=1e-5, atol=1e-6)
        assert not torch.equal(r, s)  # the parameters moved: the comparison is not vacuous


def test_fastest_adam_is_fused_where_torch_has_it():
    opt = optim.adam(_params(0), lr=1e-3)
    group = opt.param_groups[0]
    assert group["fused"] or group["foreach"]


@pytest.mark.parametrize("implementation", ["fastest", "foreach"])
def test_sgd_implementations_match_the_reference(implementation):
    fast = _run(lambda p: optim.sgd(p, lr=0.1, implementation=implementation))
    reference = _run(lambda p: optim.sgd(p, lr=0.1, implementation="for-loop"))
    for f, r in zip(fast, reference, strict=True):
        torch.testing.assert_close(f, r, rtol=1e-6, atol=1e-6)


def test_clip_grad_norm_matches_torch():
    a, b = _params(0), _params(0)
    for x, y in zip(a, b, strict=True):
        x.grad = torch.full_like(x, 0.3)
        y.grad = torch.full_like(y, 0.3)
    norm = optim.clip_grad_norm_(a, 0.5)
    expected = torch.nn.utils.clip_grad_norm_(b, 0.5, foreach=False)
    torch.testing.assert_close(norm, expected)
    for x, y in zip(a, b, strict=True):
        torch.testing.assert_close(x.grad, y.grad)
    assert torch.stack([x.grad.norm() for x in a]).norm().item() == pytest.approx(0.5, rel=1e-4)


def test_unknown_implementation_names_the_choices():
    with pytest.raises(ValueError, match="fastest, foreach, for-loop"):
        optim.adam(_params(0), lr=1e-3, implementation="magic")
