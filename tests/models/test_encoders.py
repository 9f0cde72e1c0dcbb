"""The ResNet-18 image encoder of the baselines, and the EMA of the weights."""

from __future__ import annotations

import pytest
import timm
import torch
from torch import nn

from maeselect.models.ema import EMA
from maeselect.models.encoders import ResNetEncoder

H = 64  # 2x2 trunk feature map


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny models: a second thread only adds contention on the shared 2-core machine (up to 20x slower)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


def views(b: int = 2, n: int = 2, seed: int = 0) -> torch.Tensor:
    return torch.rand(b, n, 3, H, H, generator=torch.Generator().manual_seed(seed))


@pytest.fixture(scope="module")
def encoder() -> ResNetEncoder:
    torch.manual_seed(0)
    return ResNetEncoder(num_views=2, out_dim=32).eval()


def test_no_batchnorm_only_groupnorm(encoder):
    kinds = {type(m) for m in encoder.modules()}
    assert not any(issubclass(k, nn.modules.batchnorm._BatchNorm) for k in kinds)
    norms = [m for m in encoder.modules() if isinstance(m, nn.GroupNorm)]
    assert len(norms) == 20 and all(m.num_groups == m.num_channels // 16 for m in norms)


def test_avg_shapes_view_embedding_and_batch_independence(encoder):
    x = views()
    ids = torch.tensor([[0, 1], [0, 1]])
    with torch.no_grad():
        tokens = encoder(x, ids)
        assert tokens.shape == (2, 2, 32) and encoder.tokens_per_view(H) == 1
        # The view id changes the token (the decoder must know which camera it sees).
        swapped = encoder(x, ids.flip(-1))
        assert not torch.allclose(tokens, swapped)
        # GroupNorm: a sample's tokens do not depend on the rest of the batch.
        torch.testing.assert_close(encoder(x[:1], ids[:1]), tokens[:1], atol=1e-5, rtol=1e-5)
        single = encoder(x[:, 1:], ids[:, 1:])
        torch.testing.assert_close(single[:, 0], tokens[:, 1], atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("spatial, k", [("softmax", 1), ("tokens", 4)])
def test_other_spatial_modes(spatial, k):
    torch.manual_seed(0)
    enc = ResNetEncoder(num_views=3, out_dim=32, spatial=spatial, num_keypoints=8)
    x = views(n=2)
    ids = torch.tensor([[2, 0], [1, 2]])
    tokens = enc(x, ids)
    assert tokens.shape == (2, 2 * k, 32) and enc.tokens_per_view(H) == k
    tokens.sum().backward()
    assert enc.trunks[0].conv1.weight.grad.abs().sum() > 0


def test_separate_backbones_per_view():
    torch.manual_seed(0)
    enc = ResNetEncoder(num_views=2, out_dim=16, share_backbone=False).eval()
    assert len(enc.trunks) == 2
    x = views(n=1)
    with torch.no_grad():
        mixed = enc(x, torch.tensor([[0], [1]]))
        torch.testing.assert_close(mixed[1:], enc(x[1:], torch.tensor([[1]])), atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(mixed[:1], enc(x[:1], torch.tensor([[0]])), atol=1e-5, rtol=1e-5)


def test_imagenet_normalisation_inside(encoder):
    assert torch.allclose(encoder.mean.flatten(), torch.tensor([0.485, 0.456, 0.406]))
    assert torch.allclose(encoder.std.flatten(), torch.tensor([0.229, 0.224, 0.225]))


def test_bad_inputs_are_named(encoder):
    with pytest.raises(ValueError, match="spatial"):
        ResNetEncoder(spatial="max")
    with pytest.raises(TypeError, match="float"):
        encoder((views() * 255).to(torch.uint8), torch.zeros(2, 2, dtype=torch.long))
    with pytest.raises(ValueError, match="view ids"):
        encoder(views(), torch.full((2, 2), 5))


def test_pretrained_without_hub_raises_clearly(monkeypatch, tmp_path):
    import huggingface_hub.constants

    # Fail fast instead of retrying the (unreachable) Hub for ~50 s.
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path / "hub"))  # an empty cache
    with pytest.raises(RuntimeError, match="weights=<path"):
        ResNetEncoder(pretrained=True)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        ResNetEncoder(weights=str(tmp_path / "missing.pth"))


def test_weights_from_a_local_file(tmp_path):
    torch.manual_seed(1)
    source = timm.create_model("resnet18", pretrained=False)
    path = tmp_path / "resnet18.pth"
    torch.save(source.state_dict(), path)
    enc = ResNetEncoder(weights=str(path), out_dim=16)
    torch.testing.assert_close(enc.trunks[0].conv1.weight, source.conv1.weight)
    torch.testing.assert_close(enc.trunks[0].layer4[1].conv2.weight, source.layer4[1].conv2.weight)


# ----------------------------------------------------------------------------------------------- EMA


def small_model() -> nn.Module:
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(3, 4), nn.LayerNorm(4), nn.Linear(4, 2))
    model[1].requires_grad_(False)  # a frozen part is copied, not averaged
    return model


def perturb(model: nn.Module, seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn(p.shape, generator=g))


def test_ema_decay_schedule_is_diffusion_policys():
    ema = EMA(small_model())
    assert ema.decay(0) == 0.0 and ema.decay(1) == 0.0
    assert ema.decay(2) == pytest.approx(1 - 2 ** -0.75)
    assert ema.decay(10) == pytest.approx(1 - 10 ** -0.75)
    assert ema.decay(10**9) == 0.9999


def test_ema_update_matches_closed_form():
    model = small_model()
    ema = EMA(model)
    for seed in range(2):  # the first two updates copy (decay 0)
        perturb(model, seed)
        ema.update(model)
    torch.testing.assert_close(ema.get_buffer("0-weight"), model[0].weight)
    old = {n: ema.get_buffer(n.replace(".", "-")).clone() for n, _ in model.named_parameters()}
    perturb(model, 5)
    decay = 1 - 2 ** -0.75
    assert ema.decay() == pytest.approx(decay)
    ema.update(model)
    assert int(ema.num_updates) == 3
    for name, param in model.named_parameters():
        got = ema.get_buffer(name.replace(".", "-"))
        expected = decay * old[name] + (1 - decay) * param if param.requires_grad else param
        torch.testing.assert_close(got, expected.detach())
    assert not torch.allclose(ema.get_buffer("0-weight"), model[0].weight)


def test_ema_average_parameters_and_copy_to():
    model = small_model()
    ema = EMA(model)
    averaged = model[0].weight.detach().clone()
    perturb(model, 1)
    current = model[0].weight.detach().clone()
    with ema.average_parameters(model):
        torch.testing.assert_close(model[0].weight.detach(), averaged)
    torch.testing.assert_close(model[0].weight.detach(), current)
    ema.copy_to(model)
    torch.testing.assert_close(model[0].weight.detach(), averaged)


def test_ema_state_dict_round_trip_and_owner_checkpoint():
    model = small_model()
    ema = EMA(model)
    for seed in range(4):
        perturb(model, seed)
        ema.update(model)
    fresh = EMA(small_model())
    fresh.load_state_dict(ema.state_dict())
    assert int(fresh.num_updates) == 4
    for key, value in ema.state_dict().items():
        assert torch.equal(fresh.state_dict()[key], value)

    # Held by a module (as the LightningModule will), it is checkpointed but not optimised.
    class Owner(nn.Module):
        def __init__(self):
            super().__init__()
            self.net = small_model()
            self.ema = EMA(self.net)

    owner = Owner()
    assert any(k.startswith("ema.") for k in owner.state_dict())
    assert all(not n.startswith("ema.") for n, _ in owner.named_parameters())
    with pytest.raises(ValueError, match="differ"):
        ema.update(nn.Linear(3, 4))


@pytest.mark.parametrize("stages, stride", [(2, 8), (3, 16)])
def test_truncated_trunk_keeps_position_at_small_sizes(stages, stride):
    torch.manual_seed(0)
    enc = ResNetEncoder(num_views=2, out_dim=16, spatial="tokens", stages=stages)
    full = ResNetEncoder(num_views=2, out_dim=16, spatial="tokens")
    x = views(n=1)
    ids = torch.tensor([[0], [1]])
    assert enc(x, ids).shape == (2, (H // stride) ** 2, 16) == (2, enc.tokens_per_view(H), 16)
    # The dropped stages hold no parameters (they are gone, not just unused).
    assert sum(p.numel() for p in enc.parameters()) < sum(p.numel() for p in full.parameters()) / 2
    assert all(not hasattr(t, "layer4") or isinstance(t.layer4, nn.Identity) for t in enc.trunks)
    # Keypoints of a truncated trunk still learn end to end.
    kp = ResNetEncoder(num_views=2, out_dim=16, spatial="softmax", num_keypoints=4, stages=stages)
    kp(x, ids).sum().backward()
    assert kp.trunks[0].conv1.weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="stages must be 1, 2, 3 or 4"):
        ResNetEncoder(stages=5)
