"""Tests of the discrete MADDPG update: targets, masks, losses, burn-in, hidden resets."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from covermarl.algos.maddpg import MADDPG, Batch, Dims, MADDPGConfig, NonFiniteLossError
from covermarl.env.config import EnvConfig
from covermarl.env.core import CoverageCore
from covermarl.exploration.curiosity import CuriosityConfig
from covermarl.models.config import ModelConfig

torch.set_num_threads(1)

K, A = 2, 5
PIL_DIMS = Dims(grid_shape=(1, 3, 3), vector_dim=2, state_shape=(5, 4, 4), state_vector_dim=8,
                n_agents=K)  # fmt: skip
ETR_DIMS = Dims(grid_shape=(3, 3, 3), vector_dim=4, state_shape=(5, 4, 4), state_vector_dim=8,
                n_agents=K)  # fmt: skip
SMALL_MLP = ModelConfig(actor_hidden=(16,), critic_hidden=(16,))
LSTM = ModelConfig(actor="cnn_lstm", critic="cnn")


def make_learner(shared: bool = False, model: ModelConfig = SMALL_MLP, seed: int = 0,
                 curiosity: bool = False, **algo: float) -> MADDPG:  # fmt: skip
    """A tiny learner (PIL dims for MLP actors, ETR dims otherwise)."""
    dims = PIL_DIMS if model.actor == "mlp" else ETR_DIMS
    cfg = MADDPGConfig(share_parameters=shared, **algo)
    return MADDPG(dims, cfg, model, CuriosityConfig(enabled=curiosity), seed=seed)


def make_batch(dims: Dims, t: int = 1, b: int = 6, seed: int = 0, burn_in: int = 0) -> Batch:
    """A random but valid batch (T,B): masks always allow NoOp."""
    g = torch.Generator().manual_seed(seed)
    c, z, _ = dims.grid_shape
    k, s = dims.n_agents, dims.state_vector_dim

    def ints(hi: int, *shape: int) -> torch.Tensor:
        return torch.randint(0, hi, shape, generator=g)

    def mask() -> torch.Tensor:
        m = torch.rand(t, b, k, A, generator=g) > 0.4
        m[..., 4] = True
        return m

    code_hi = 4 if c == 1 else 3
    return Batch(
        grid=ints(code_hi, t, b, k, c, z, z).to(torch.uint8),
        vector=torch.rand(t, b, k, dims.vector_dim, generator=g),
        mask=mask(),
        state_grid=ints(2, t, b, *dims.state_shape).to(torch.uint8),
        state_vector=torch.rand(t, b, s, generator=g),
        action=torch.full((t, b, k), 4, dtype=torch.int64),
        reward=torch.randn(t, b, k, generator=g),
        terminated=torch.zeros(t, b, k, dtype=torch.bool),
        next_grid=ints(code_hi, t, b, k, c, z, z).to(torch.uint8),
        next_vector=torch.rand(t, b, k, dims.vector_dim, generator=g),
        next_mask=mask(),
        next_state_grid=ints(2, t, b, *dims.state_shape).to(torch.uint8),
        next_state_vector=torch.rand(t, b, s, generator=g),
        first=torch.zeros(t, b, dtype=torch.bool),
        weights=torch.ones(b),
        burn_in=burn_in,
    )


def spy_target_joints(learner: MADDPG) -> list[torch.Tensor]:
    """The joint actions fed to the target critics by every later update, in call order."""
    seen: list[torch.Tensor] = []
    original = learner.critic_forward

    def spy(sg: torch.Tensor, sv: torch.Tensor, joints: torch.Tensor, target: bool = False,
            frozen: bool = False):  # fmt: skip
        if target:
            seen.append(joints.clone())
        return original(sg, sv, joints, target, frozen)

    learner.critic_forward = spy  # type: ignore[method-assign,assignment]
    return seen


def params(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("shared", [False, True])
def test_target_actions_respect_next_masks(shared: bool) -> None:
    learner = make_learner(shared)
    batch = make_batch(PIL_DIMS, b=32)
    # only one allowed next action per row: 0 for agent 0, 3 for agent 1
    nm = torch.zeros_like(batch.next_mask)
    nm[..., 0, 0] = True
    nm[..., 1, 3] = True
    batch.next_mask = nm
    seen = spy_target_joints(learner)
    learner.update(batch)
    assert len(seen) == 1
    joint = seen[0].reshape(32, K, K, A)  # (N, critic i, agent j, A)
    assert torch.equal(joint.sum(-1), torch.ones(32, K, K))  # one-hot
    assert torch.equal(joint[:, :, 0].argmax(-1), torch.zeros(32, K, dtype=torch.int64))
    assert torch.equal(joint[:, :, 1].argmax(-1), torch.full((32, K), 3))


def test_terminated_agents_do_not_bootstrap_truncation_does() -> None:
    learner = make_learner()
    batch = make_batch(PIL_DIMS, b=16)
    batch.terminated[:] = True
    m, _ = learner.train_step(batch)
    assert m["q_target_mean"] == pytest.approx(m["reward_mean"], abs=1e-6)  # y = r
    learner2 = make_learner()
    batch2 = make_batch(PIL_DIMS, b=16)  # not terminated (e.g. truncated): y = r + gamma Q'
    m2, _ = learner2.train_step(batch2)
    assert abs(m2["q_target_mean"] - m2["reward_mean"]) > 1e-4


def test_importance_weights_scale_the_critic_loss() -> None:
    batch = make_batch(PIL_DIMS, b=16)
    zero = make_learner()
    before = params(zero.critics)
    batch.weights = torch.zeros(16)
    m, _ = zero.train_step(batch)
    assert m["critic_loss"] == 0.0
    assert same(params(zero.critics), before)  # zero weights: no critic change
    one = make_learner()
    batch.weights = torch.ones(16)
    one.update(batch)
    assert not same(params(one.critics), before)


@pytest.mark.parametrize("shared", [False, True])
def test_update_changes_actors_and_soft_updates_targets(shared: bool) -> None:
    learner = make_learner(shared, tau=0.01)
    a0, t0 = params(learner.actors), params(learner.target_actors)
    _, td = learner.train_step(make_batch(PIL_DIMS))
    a1, t1 = params(learner.actors), params(learner.target_actors)
    assert not same(a0, a1)  # gradient reached the actor through the straight-through sample
    for x0, x1, y1 in zip(t0, t1, a1, strict=True):
        torch.testing.assert_close(x1, x0 + 0.01 * (y1 - x0))
    assert td.shape == (1, 6) and (td >= 0).all()


def test_act_samples_only_allowed_actions() -> None:
    learner = make_learner()
    core = CoverageCore(EnvConfig(height=4, width=4, n_static_obstacles=3, n_agents=K,
                                  observation="pil", window=3), num_envs=8)  # fmt: skip
    obs = core.reset(0)
    hidden = learner.initial_hidden(8)
    for _ in range(30):
        actions, hidden, _ = learner.act(obs, hidden, explore=True)
        assert np.take_along_axis(obs.mask, actions[..., None], -1).all()
        obs = core.step(actions).obs
    greedy, _, _ = learner.act(obs, hidden, explore=False)
    assert np.take_along_axis(obs.mask, greedy[..., None], -1).all()


def test_nan_loss_raises_naming_the_loss() -> None:
    learner = make_learner()
    batch = make_batch(PIL_DIMS)
    batch.reward[0, 0, 0] = float("nan")
    before = params(learner.critics)
    with pytest.raises(NonFiniteLossError, match="critic_loss"):
        learner.update(batch)
    assert same(params(learner.critics), before)


@pytest.mark.parametrize("shared", [False, True])
def test_recurrent_burn_in_steps_carry_no_loss(shared: bool) -> None:
    burn, t = 3, 5
    base = make_batch(ETR_DIMS, t=t, b=4, burn_in=burn)
    other = dataclasses.replace(base)
    # change everything but the observations in the burn-in steps (obs only warm the LSTM)
    other.reward = base.reward.clone()
    other.reward[:burn] += 100.0
    other.action = base.action.clone()
    other.action[:burn] = 0
    other.state_grid = base.state_grid.clone()
    other.state_grid[:burn] = 1
    other.next_state_vector = base.next_state_vector.clone()
    other.next_state_vector[:burn] = 0.5
    other.terminated = base.terminated.clone()
    other.terminated[:burn] = True
    results = []
    for b in (base, other):
        learner = make_learner(shared, model=LSTM)
        m, td = learner.train_step(b)
        results.append((m, td, params(learner.actors), params(learner.critics)))
    (m1, td1, a1, c1), (m2, td2, a2, c2) = results
    assert td1.shape == (t - burn, 4)
    np.testing.assert_array_equal(td1, td2)
    assert m1 == m2
    assert same(a1, a2) and same(c1, c2)


def test_burn_in_observations_do_warm_the_lstm() -> None:
    base = make_batch(ETR_DIMS, t=4, b=4, burn_in=2)
    other = dataclasses.replace(base, grid=base.grid.clone())
    other.grid[:2] = 0
    m1, _ = make_learner(model=LSTM).train_step(base)
    m2, _ = make_learner(model=LSTM).train_step(other)
    assert m1["actor_loss"] != m2["actor_loss"]


@pytest.mark.parametrize("shared", [False, True])
def test_act_resets_hidden_state_at_episode_start(shared: bool) -> None:
    learner = make_learner(shared, model=LSTM)
    core = CoverageCore(EnvConfig(height=4, width=4, n_static_obstacles=2, n_agents=K,
                                  observation="etr", window=3), num_envs=3)  # fmt: skip
    obs = core.reset(1)
    hidden = learner.initial_hidden(3)
    for _ in range(4):
        actions, hidden, _ = learner.act(obs, hidden, explore=False)
        obs = core.step(actions).obs
    assert hidden is not None and hidden[0].abs().sum() > 0
    obs.first[:] = [True, False, True]
    _, h_cont, _ = learner.act(obs, hidden, explore=False)
    _, h_fresh, _ = learner.act(obs, learner.initial_hidden(3), explore=False)
    assert h_cont is not None and h_fresh is not None
    for rows_equal, i in ((True, 0), (False, 1), (True, 2)):
        assert torch.equal(h_cont[0][i], h_fresh[0][i]) is rows_equal


def test_state_dict_round_trip_gives_identical_updates() -> None:
    a = make_learner(model=LSTM, curiosity=True)
    a.update(make_batch(ETR_DIMS, t=3, b=4, burn_in=1, seed=1))
    b = make_learner(model=LSTM, curiosity=True, seed=5)
    b.load_state_dict(a.state_dict())
    batch = make_batch(ETR_DIMS, t=3, b=4, burn_in=1, seed=2)
    ma, _ = a.train_step(batch)
    mb, _ = b.train_step(batch)
    assert ma == mb
    for name, net in a.networks().items():
        assert same(params(net), params(b.networks()[name])), name
