"""Tests for the curiosity module (ICM-style intrinsic reward)."""

from __future__ import annotations

import pytest
import torch

from covermarl.exploration.curiosity import CuriosityModule, RunningMeanStd

torch.set_num_threads(1)


def transition(
    b: int, z: int, gen: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Random ETR transition (grid, vector, action, next_grid, next_vector)."""

    def obs() -> tuple[torch.Tensor, torch.Tensor]:
        occ = torch.randint(0, 3, (b, 1, z, z), generator=gen)
        static = torch.randint(0, 2, (b, 1, z, z), generator=gen)
        visits = torch.randint(0, 256, (b, 1, z, z), generator=gen)
        return torch.cat([occ, static, visits], 1).to(torch.uint8), torch.rand(b, 4, generator=gen)

    g, v = obs()
    g2, v2 = obs()
    return g, v, torch.randint(0, 5, (b,), generator=gen), g2, v2


@pytest.mark.parametrize("z", [3, 5, 9, 17])
def test_shapes_and_no_grad(z: int) -> None:
    gen = torch.Generator().manual_seed(z)
    cm = CuriosityModule(3, z, 4)
    tr = transition(6, z, gen)
    r = cm.intrinsic_reward(*tr)
    assert r.shape == (6,) and r.dtype == torch.float32
    assert not r.requires_grad and r.grad_fn is None
    # L2-normalised features bound the squared error to [0, 4].
    assert (r >= 0).all() and (r <= 4.0 + 1e-5).all()
    phi = cm.features(tr[0], tr[1])
    assert phi.shape == (6, 64)
    assert torch.allclose(phi.norm(dim=1), torch.ones(6), atol=1e-5)
    loss = cm.loss(*tr)
    assert loss.total.shape == () and loss.total.requires_grad


def test_pil_observation_supported() -> None:
    cm = CuriosityModule(1, 5, 2)
    g = torch.randint(0, 4, (3, 1, 5, 5)).to(torch.uint8)
    r = cm.intrinsic_reward(g, torch.rand(3, 2), torch.tensor([0, 1, 4]), g, torch.rand(3, 2))
    assert r.shape == (3,)


def test_prediction_error_falls_on_repeated_transition() -> None:
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1)
    cm = CuriosityModule(3, 5, 4)
    tr = transition(8, 5, gen)
    opt = torch.optim.Adam(cm.parameters(), lr=1e-3)
    before = cm.intrinsic_reward(*tr).mean().item()
    inv_before = cm.loss(*tr).inverse.item()
    for _ in range(40):
        opt.zero_grad()
        cm.loss(*tr).total.backward()
        opt.step()
    after = cm.intrinsic_reward(*tr).mean().item()
    assert after < 0.5 * before
    # The inverse head (which trains the features) also learns.
    assert cm.loss(*tr).inverse.item() < inv_before


def test_forward_loss_does_not_train_features() -> None:
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(2)
    cm = CuriosityModule(3, 5, 4)
    tr = transition(4, 5, gen)
    cm.loss(*tr).forward.backward()
    # phi is detached in the forward loss: feature net gets no gradient from it.
    for p in list(cm.conv.parameters()) + list(cm.embed.parameters()):
        assert p.grad is None or p.grad.abs().sum() == 0
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in cm.forward_model.parameters())
    cm.zero_grad()
    cm.loss(*tr).inverse.backward()
    assert cm.embed.weight.grad is not None and cm.embed.weight.grad.abs().sum() > 0


def test_novel_transition_more_rewarding_after_training() -> None:
    torch.manual_seed(3)
    gen = torch.Generator().manual_seed(3)
    cm = CuriosityModule(3, 5, 4)
    seen = transition(8, 5, gen)
    novel = transition(8, 5, gen)
    opt = torch.optim.Adam(cm.parameters(), lr=1e-3)
    for _ in range(60):
        opt.zero_grad()
        cm.loss(*seen).total.backward()
        opt.step()
    assert cm.intrinsic_reward(*novel).mean() > cm.intrinsic_reward(*seen).mean()


def test_determinism() -> None:
    gen = torch.Generator().manual_seed(4)
    tr = transition(4, 3, gen)
    rs = []
    for _ in range(2):
        torch.manual_seed(11)
        rs.append(CuriosityModule(3, 3, 4).intrinsic_reward(*tr))
    assert torch.equal(rs[0], rs[1])


def test_reward_normalisation() -> None:
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(5)
    cm = CuriosityModule(3, 3, 4, normalise_reward=True)
    raw = CuriosityModule(3, 3, 4)
    raw.load_state_dict(cm.state_dict())
    tr = transition(64, 3, gen)
    r = cm.intrinsic_reward(*tr)
    assert cm.reward_stats.count.item() == 64
    expected = raw.intrinsic_reward(*tr) / cm.reward_stats.std.float()
    assert torch.allclose(r, expected, atol=1e-5)
    assert (r >= 0).all()
    # update_stats=False leaves the statistics alone.
    cm.intrinsic_reward(*tr, update_stats=False)
    assert cm.reward_stats.count.item() == 64
    # Statistics are saved with the module.
    assert "reward_stats.var" in cm.state_dict()


def test_running_mean_std_matches_batch_statistics() -> None:
    x = torch.randn(1000, dtype=torch.float64) * 3 + 2
    rms = RunningMeanStd()
    for chunk in x.split(137):
        rms.update(chunk)
    assert torch.isclose(rms.mean, x.mean(), atol=1e-9)
    assert torch.isclose(rms.var, x.var(unbiased=False), atol=1e-9)
    assert rms.count.item() == 1000


def test_bad_inputs_raise() -> None:
    gen = torch.Generator().manual_seed(6)
    cm = CuriosityModule(3, 5, 4)
    g, v, a, g2, v2 = transition(4, 5, gen)
    with pytest.raises(ValueError, match="grid"):
        cm.intrinsic_reward(g[:, :, :3, :3], v, a, g2[:, :, :3, :3], v2)
    with pytest.raises(ValueError, match="next_grid"):
        cm.intrinsic_reward(g, v, a, g2[:2], v2)
    with pytest.raises(ValueError, match="vector"):
        cm.intrinsic_reward(g, v[:, :3], a, g2, v2[:, :3])
    with pytest.raises(ValueError, match="action"):
        cm.intrinsic_reward(g, v, a.float(), g2, v2)
    with pytest.raises(ValueError, match="action"):
        cm.intrinsic_reward(g, v, a + 5, g2, v2)
    with pytest.raises(ValueError, match="grid_channels"):
        CuriosityModule(2, 5, 4)
