import pytest
import torch
from torch import nn

from reedrl.errors import ConfigError
from reedrl.nn.conv import EnsembleConvEncoder, conv_output_size

E, C, HIDDEN, EMBED, SIDE = 3, 3, 4, 5, 50


@pytest.fixture(autouse=True)
def _single_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _encoder(seed: int = 0, **kwargs) -> EnsembleConvEncoder:
    args = dict(num_members=E, in_channels=C, hidden_channels=HIDDEN, embed_size=EMBED,
                image_size=SIDE)
    args.update(kwargs)
    return EnsembleConvEncoder(**args, generator=torch.Generator().manual_seed(seed))


def _member_reference(encoder: EnsembleConvEncoder, member: int) -> nn.Sequential:
    """The paper listing's plain nn.Sequential with member ``member``'s weights copied in."""
    hidden, in_ch = encoder.hidden_channels, encoder.in_channels
    convs = [nn.Conv2d(in_ch, hidden, 3, stride=1), nn.Conv2d(hidden, hidden, 3, stride=1),
             nn.Conv2d(hidden, hidden, 3, stride=1)]
    rows = slice(member * hidden, (member + 1) * hidden)
    with torch.no_grad():
        for conv, weight, bias in zip(convs, encoder.conv_weights, encoder.conv_biases, strict=True):
            conv.weight.copy_(weight[rows])
            conv.bias.copy_(bias[rows])
        linear = nn.Linear(encoder.conv_out_size, encoder.embed_size)
        linear.weight.copy_(encoder.linear_weight[member].T)
        linear.bias.copy_(encoder.linear_bias[member, 0])
    layers = []
    for conv in convs:
        layers += [conv, nn.ReLU(), nn.MaxPool2d(2, 2)]
    return nn.Sequential(*layers, nn.Flatten(), linear, nn.LeakyReLU(negative_slope=1e-2))


def _frames(shape, seed=1):
    return torch.randint(0, 256, shape, dtype=torch.uint8,
                         generator=torch.Generator().manual_seed(seed))


def test_conv_output_size_matches_listing():
    assert conv_output_size(50) == 4  # 50 -conv-> 48 -pool-> 24 -> 22 -> 11 -> 9 -> 4
    assert _encoder().conv_out_size == HIDDEN * 16


def test_matches_per_member_plain_modules_for_shared_and_per_member_input():
    encoder = _encoder()
    shared = _frames((4, C, SIDE, SIDE))
    per_member = _frames((E, 4, C, SIDE, SIDE), seed=2)
    out_shared, out_member = encoder(shared), encoder(per_member)
    assert out_shared.shape == out_member.shape == (E, 4, EMBED)
    for e in range(E):
        reference = _member_reference(encoder, e)
        torch.testing.assert_close(out_shared[e], reference(shared.float() / 255.0))
        torch.testing.assert_close(out_member[e], reference(per_member[e].float() / 255.0))


def test_uint8_is_scaled_and_float_used_as_given():
    encoder = _encoder()
    frames = _frames((2, C, SIDE, SIDE))
    torch.testing.assert_close(encoder(frames), encoder(frames.float() / 255.0))


def test_members_are_independent():
    encoder = _encoder()
    frames = _frames((E, 3, C, SIDE, SIDE))
    before = encoder(frames)
    with torch.no_grad():
        for weight in encoder.conv_weights:
            weight[:HIDDEN] += 1.0  # member 0's rows only
        encoder.linear_weight[0] += 1.0
    after = encoder(frames)
    assert not torch.allclose(after[0], before[0])
    torch.testing.assert_close(after[1:], before[1:], rtol=0, atol=0)
    # Changing member 0's input does not move member 1's output either.
    other = frames.clone()
    other[0] = 255 - other[0]
    torch.testing.assert_close(encoder(other)[1:], after[1:], rtol=0, atol=0)


def test_reset_parameters_deterministic_and_members_differ():
    a, b = _encoder(seed=7), _encoder(seed=7)
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    assert not torch.equal(a.linear_weight, _encoder(seed=8).linear_weight)
    first = a.conv_weights[0]
    assert not torch.equal(first[:HIDDEN], first[HIDDEN:2 * HIDDEN])
    bound = 1.0 / (C * 9) ** 0.5  # nn.Conv2d's default law
    assert first.abs().max() <= bound and first.abs().max() > 0.9 * bound


def test_grayscale_input_and_gradients_flow():
    encoder = _encoder(in_channels=1)
    out = encoder(torch.rand(2, 1, SIDE, SIDE))
    out.sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in encoder.parameters())


def test_bad_inputs_raise():
    encoder = _encoder()
    with pytest.raises(ValueError, match="frames must"):
        encoder(torch.zeros(2, 2, C, SIDE, SIDE))  # 2 members != 3
    with pytest.raises(ValueError, match="frames must end"):
        encoder(torch.zeros(2, 1, SIDE, SIDE))
    with pytest.raises(ConfigError, match="hidden_channels"):
        _encoder(hidden_channels=0)
    with pytest.raises(ConfigError, match="image_size"):
        _encoder(image_size=10)
    with pytest.raises(TypeError):
        EnsembleConvEncoder(E, C, HIDDEN, EMBED)  # no generator


def test_normalize_standardises_the_scaled_frames_and_grayscale_uses_luma_stats():
    from reedrl.nn.conv import IMAGENET_MEAN, IMAGENET_STD, imagenet_normalization

    plain, normalised = _encoder(seed=3), _encoder(seed=3, normalize=imagenet_normalization(C))
    frames = torch.randint(0, 256, (6, C, SIDE, SIDE), dtype=torch.uint8, generator=torch.Generator().manual_seed(4))
    mean = torch.tensor(IMAGENET_MEAN)[:, None, None]
    std = torch.tensor(IMAGENET_STD)[:, None, None]
    expected = plain((frames.float() / 255 - mean) / std)
    torch.testing.assert_close(normalised(frames), expected)
    assert not torch.allclose(normalised(frames), plain(frames))
    (gray_mean,), (gray_std,) = imagenet_normalization(1)
    assert gray_mean == pytest.approx(0.299 * 0.485 + 0.587 * 0.456 + 0.114 * 0.406)
    assert gray_std == pytest.approx(0.299 * 0.229 + 0.587 * 0.224 + 0.114 * 0.225)
    with pytest.raises(ConfigError, match="normalize"):
        _encoder(normalize=((0.5,), (0.5,)))  # one value for three channels


def test_generator_none_leaves_initialisation_to_the_owner():
    with torch.device("meta"):
        encoder = EnsembleConvEncoder(E, C, HIDDEN, EMBED, SIDE, generator=None)
    encoder.to_empty(device="cpu")
    encoder.reset_parameters(torch.Generator().manual_seed(0))
    reference = _encoder(seed=0)
    for a, b in zip(encoder.parameters(), reference.parameters(), strict=True):
        torch.testing.assert_close(a, b)
