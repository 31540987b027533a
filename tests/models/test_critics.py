"""Tests for the centralised critics (MLP and CNN), the state scaling and the factory."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from covermarl.models import (
    CNNCritic,
    MLPCritic,
    build_critic,
    count_parameters,
    normalise_state_grid,
)
from covermarl.models.mlp import CriticNet

torch.set_num_threads(1)

GRIDS = [(10, 10), (20, 20), (7, 13)]


def state(
    b: int, h: int, w: int, k: int, gen: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """Random raw state: state_grid (b, 5, h, w) uint8, state_vector (b, 2 + 3k)."""
    agents = torch.randint(0, k + 1, (b, 1, h, w), generator=gen)
    binary = torch.randint(0, 2, (b, 2, h, w), generator=gen)
    visits = torch.randint(0, 256, (b, 1, h, w), generator=gen)
    covered = (visits > 0).long()
    grid = torch.cat([agents, binary, visits, covered], dim=1).to(torch.uint8)
    return grid, torch.rand(b, 2 + 3 * k, generator=gen)


def joint(b: int, k: int, gen: torch.Generator) -> torch.Tensor:
    """Random joint one-hot action (b, k * 5)."""
    idx = torch.randint(0, 5, (b, k), generator=gen)
    return F.one_hot(idx, 5).float().reshape(b, k * 5)


def test_normalise_state_grid() -> None:
    g = torch.zeros(1, 5, 1, 3, dtype=torch.uint8)
    g[0, 0, 0] = torch.tensor([0, 1, 3])  # agents 1 + index, k = 3
    g[0, 3, 0] = torch.tensor([0, 1, 255])
    out = normalise_state_grid(g, n_agents=3)
    assert torch.allclose(out[0, 0, 0], torch.tensor([0, 1 / 3, 1.0]))
    assert out[0, 3, 0, 0] == 0 and torch.isclose(out[0, 3, 0, 2], torch.tensor(1.0))
    assert 0 < out[0, 3, 0, 1] < 0.2
    assert float(out.max()) <= 1.0
    with pytest.raises(ValueError, match="state_grid"):
        normalise_state_grid(torch.zeros(1, 4, 3, 3), 2)


@pytest.mark.parametrize(("h", "w"), GRIDS)
@pytest.mark.parametrize("kind", ["mlp", "cnn"])
def test_critic_shapes(h: int, w: int, kind: str) -> None:
    k = 3
    gen = torch.Generator().manual_seed(h * w)
    critic = build_critic(kind, (5, h, w), 2 + 3 * k, n_agents=k)
    assert isinstance(critic, CriticNet)
    sg, sv = state(4, h, w, k, gen)
    a = joint(4, k, gen)
    q = critic(sg, sv, a)
    assert q.shape == (4, 1) and torch.isfinite(q).all()
    # (B, k, A) joint action gives the same result as (B, k*A).
    assert torch.equal(critic(sg, sv, a.reshape(4, k, 5)), q)


def test_mlp_critic_has_four_layers() -> None:
    critic = MLPCritic(5 * 10 * 10 + 8, n_agents=2)
    assert sum(isinstance(m, torch.nn.Linear) for m in critic.modules()) == 4


def test_cnn_critic_stays_small_on_20x20() -> None:
    small = CNNCritic(height=10, width=10, state_vector_dim=8, n_agents=2)
    large = CNNCritic(height=20, width=20, state_vector_dim=8, n_agents=2)
    # Stride 2 then a pool capped at 8x8: 32*5*5 features for 10x10, 32*8*8 for 20x20
    # (full resolution would be 32*20*20 = 12800 inputs to the 256-unit layer, ~3.3M weights).
    extra = 8 + 2 * 5
    assert small.net[0].in_features == 32 * 5 * 5 + extra
    assert large.net[0].in_features == 32 * 8 * 8 + extra
    assert count_parameters(large) < 1_000_000


@pytest.mark.parametrize("kind", ["mlp", "cnn"])
def test_critic_depends_on_action_state_and_agent_id(kind: str) -> None:
    torch.manual_seed(0)
    k = 2
    gen = torch.Generator().manual_seed(1)
    critic = build_critic(kind, (5, 10, 10), 2 + 3 * k, n_agents=k, n_agent_ids=k)
    sg, sv = state(3, 10, 10, k, gen)
    a = joint(3, k, gen)
    q = critic(sg, sv, a, agent_id=0)
    a2 = a.clone().reshape(3, k, 5).roll(1, dims=-1).reshape(3, k * 5)
    assert not torch.allclose(q, critic(sg, sv, a2, agent_id=0))
    assert not torch.allclose(q, critic(sg, sv + 1.0, a, agent_id=0))
    assert not torch.allclose(q, critic(sg, sv, a, agent_id=1))
    # Gradient reaches the joint action (MADDPG's actor update goes through it).
    a_req = a.clone().requires_grad_(True)
    critic(sg, sv, a_req, agent_id=torch.tensor([0, 1, 0])).sum().backward()
    assert a_req.grad is not None and a_req.grad.abs().sum() > 0


@pytest.mark.parametrize("kind", ["mlp", "cnn"])
def test_critic_wrong_shapes_raise(kind: str) -> None:
    k = 2
    gen = torch.Generator().manual_seed(2)
    critic = build_critic(kind, (5, 10, 10), 2 + 3 * k, n_agents=k)
    sg, sv = state(3, 10, 10, k, gen)
    a = joint(3, k, gen)
    with pytest.raises(ValueError, match="state_grid"):
        critic(sg[:, :, :9], sv, a)
    with pytest.raises(ValueError, match="state_grid"):
        critic(sg[0], sv, a)
    with pytest.raises(ValueError, match="state_vector"):
        critic(sg, sv[:, :5], a)
    with pytest.raises(ValueError, match="joint_action"):
        critic(sg, sv, a[:, :5])
    with pytest.raises(ValueError, match="joint_action"):
        critic(sg, sv, a.long())
    with pytest.raises(ValueError, match="agent_id"):
        critic(sg, sv, a, agent_id=0)


def test_cnn_critic_constructor_validation() -> None:
    with pytest.raises(ValueError, match="state_channels"):
        CNNCritic(state_channels=4, height=10, width=10, state_vector_dim=8, n_agents=2)
    with pytest.raises(ValueError, match="unknown critic kind"):
        build_critic("gnn", (5, 10, 10), 8, n_agents=2)


def test_critic_determinism() -> None:
    gen = torch.Generator().manual_seed(3)
    sg, sv = state(2, 7, 13, 2, gen)
    a = joint(2, 2, gen)
    qs = []
    for _ in range(2):
        torch.manual_seed(5)
        qs.append(build_critic("cnn", (5, 7, 13), 8, n_agents=2)(sg, sv, a))
    assert torch.equal(qs[0], qs[1])


def test_count_parameters() -> None:
    lin = torch.nn.Linear(3, 2)
    assert count_parameters(lin) == 8
    lin.bias.requires_grad_(False)
    assert count_parameters(lin) == 6
    assert count_parameters(lin, trainable_only=False) == 8
