"""The actor-side knobs of MADDPG: logit regulariser, entropy bonus, Gumbel temperature,
target policy smoothing and the actor gradient (`MADDPGConfig.logit_reg / entropy_coef /
gumbel_tau / target_actions / actor_gradient`). Each test checks the loss or the sampled
actions against the formula."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from covermarl.algos.gumbel import masked_entropy
from covermarl.algos.maddpg import MADDPGConfig
from covermarl.config_io import ConfigError
from covermarl.env.config import EnvConfig
from covermarl.env.core import CoverageCore
from covermarl.models.config import ModelConfig
from tests.algos.test_maddpg import (
    ETR_DIMS,
    PIL_DIMS,
    SMALL_MLP,
    A,
    K,
    make_batch,
    make_learner,
    params,
    same,
    spy_target_joints,
)

torch.set_num_threads(1)


def _logits_and_mask(learner, batch):  # type: ignore[no-untyped-def]
    """The online actors' logits (N,k,A) on the batch's (t=1) observations, before updating."""
    with torch.no_grad():
        logits, _ = learner.actor_forward(batch.grid[0], batch.vector[0])
    return logits, batch.mask[0]


def test_defaults_are_the_previous_behaviour() -> None:
    cfg = MADDPGConfig()
    assert (cfg.logit_reg, cfg.entropy_coef, cfg.gumbel_tau, cfg.target_actions) == (
        1.0,
        0.0,
        1.0,
        "argmax",
    )


@pytest.mark.parametrize(
    ("field", "value"),
    [("entropy_coef", -0.1), ("target_actions", "soft"), ("logit_reg", -1.0), ("gumbel_tau", 0)],
)
def test_bad_values_raise_config_error_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=f"algo.{field}"):
        MADDPGConfig(**{field: value})  # type: ignore[arg-type]


@pytest.mark.parametrize("shared", [False, True])
def test_logit_reg_adds_its_weight_times_mean_squared_logits(shared: bool) -> None:
    batch = make_batch(PIL_DIMS, b=32)
    plain, reg = make_learner(shared, logit_reg=0.0), make_learner(shared, logit_reg=0.3)
    logits, _ = _logits_and_mask(plain, batch)
    m0, _ = plain.train_step(batch)
    m1, _ = reg.train_step(batch)
    # same critic step and Gumbel draws: the losses differ by exactly the regulariser
    assert m1["critic_loss"] == m0["critic_loss"]
    expected = 0.3 * float(logits.pow(2).mean())
    assert m1["actor_loss"] - m0["actor_loss"] == pytest.approx(expected, rel=1e-5, abs=1e-7)
    assert not same(params(plain.actors), params(reg.actors))


@pytest.mark.parametrize("shared", [False, True])
def test_entropy_bonus_subtracts_its_weight_times_masked_entropy(shared: bool) -> None:
    batch = make_batch(PIL_DIMS, b=32)
    plain, bonus = make_learner(shared), make_learner(shared, entropy_coef=0.2)
    logits, mask = _logits_and_mask(plain, batch)
    m0, _ = plain.train_step(batch)
    m1, _ = bonus.train_step(batch)
    h = float(masked_entropy(logits, mask).mean())
    assert m0["entropy"] == pytest.approx(h, rel=1e-6)
    assert m1["entropy"] == pytest.approx(h, rel=1e-6)  # logged before the step, as before
    assert m1["actor_loss"] - m0["actor_loss"] == pytest.approx(-0.2 * h, rel=1e-5, abs=1e-7)


def test_entropy_bonus_raises_the_policy_entropy() -> None:
    """Without the logit regulariser and with a high learning rate the logits spread apart;
    the entropy bonus keeps the policy near uniform over the allowed actions."""
    batch = make_batch(PIL_DIMS, b=32)
    plain = make_learner(logit_reg=0.0, actor_lr=0.05)
    bonus = make_learner(logit_reg=0.0, actor_lr=0.05, entropy_coef=5.0)
    for _ in range(20):
        plain.train_step(batch)
        bonus.train_step(batch)
    logits0, mask = _logits_and_mask(plain, batch)
    logits1, _ = _logits_and_mask(bonus, batch)
    h_max = float(torch.log(mask.sum(-1).float()).mean())
    h0 = float(masked_entropy(logits0, mask).mean())
    h1 = float(masked_entropy(logits1, mask).mean())
    assert h1 > h0
    assert h1 > 0.95 * h_max  # the bonus alone drives it to (near) uniform over allowed actions


def test_gumbel_tau_changes_the_gradient_not_the_actions() -> None:
    batch = make_batch(PIL_DIMS, b=32)
    warm, cold = make_learner(gumbel_tau=1.0), make_learner(gumbel_tau=0.25)
    m1, _ = warm.train_step(batch)
    m2, _ = cold.train_step(batch)
    # forward: the same hard one-hot samples, so the same loss value ...
    assert m1["actor_loss"] == pytest.approx(m2["actor_loss"], rel=1e-6)
    # ... but the soft sample's gradient differs
    assert not same(params(warm.actors), params(cold.actors))
    # acting draws the same actions for any temperature (Gumbel-max of the logits)
    core = CoverageCore(EnvConfig(height=4, width=4, n_static_obstacles=3, n_agents=K,
                                  observation="pil", window=3), num_envs=8)  # fmt: skip
    obs = core.reset(0)
    a, b = make_learner(gumbel_tau=1.0), make_learner(gumbel_tau=0.25)
    for _ in range(10):
        act_a, _, _ = a.act(obs, None, explore=True)
        act_b, _, _ = b.act(obs, None, explore=True)
        np.testing.assert_array_equal(act_a, act_b)
        obs = core.step(act_a).obs


def test_target_action_sample_follows_the_masked_softmax() -> None:
    learner = make_learner(target_actions="sample")
    n = 40000
    logits = torch.tensor([1.0, 0.0, -1.0, 2.0, 0.5]).expand(n, 1, A).clone()
    mask = torch.tensor([True, True, False, True, True]).expand(n, 1, A).clone()
    onehot = learner.target_action(logits, mask)
    assert torch.equal(onehot.sum(-1), torch.ones(n, 1))
    freq = onehot.mean((0, 1))
    p = torch.softmax(logits[0, 0].masked_fill(~mask[0, 0], -1e9), -1)
    assert freq[2] == 0.0  # never a masked action
    torch.testing.assert_close(freq, p, atol=0.01, rtol=0)  # 4 sigma at n = 40000 is ~0.01
    # the default is the masked argmax and draws no noise
    argmax = make_learner()
    state = argmax.generator.get_state()
    assert torch.equal(argmax.target_action(logits, mask).argmax(-1), torch.full((n, 1), 3))
    assert torch.equal(argmax.generator.get_state(), state)


@pytest.mark.parametrize("shared", [False, True])
def test_sampled_target_actions_enter_the_td_target(shared: bool) -> None:
    batch = make_batch(PIL_DIMS, b=64)
    batch.next_mask[..., 1, :] = False
    batch.next_mask[..., 1, 2] = True  # agent 1 has one allowed next action
    learner = make_learner(shared, target_actions="sample")
    seen = spy_target_joints(learner)
    logits, _ = learner.actor_forward(batch.next_grid[0], batch.next_vector[0], target=True)
    m_sample, _ = learner.train_step(batch)
    joint = seen[0].reshape(64, K, K, A)[:, 0]  # critic 0's input: (N, agent j, A)
    assert torch.equal(joint.sum(-1), torch.ones(64, K))
    chosen = joint.argmax(-1)
    assert batch.next_mask[0].gather(-1, chosen[..., None]).all()  # inside the next masks
    assert torch.equal(chosen[:, 1], torch.full((64,), 2))
    greedy = logits.masked_fill(~batch.next_mask[0], -1e9).argmax(-1)
    assert (chosen[:, 0] != greedy[:, 0]).any()  # samples, not the argmax
    argmax_learner = make_learner(shared)
    m_argmax, _ = argmax_learner.train_step(batch)
    assert m_sample["q_target_mean"] != m_argmax["q_target_mean"]
    assert m_sample["reward_mean"] == m_argmax["reward_mean"]


def _q_all(learner, batch):  # type: ignore[no-untyped-def]
    """Q_i(s, a_i = a, a_-i replayed) (N,k,A) by one critic_forward per own action."""
    a_onehot = torch.nn.functional.one_hot(batch.action[0], A).float()
    eye = torch.eye(K, dtype=torch.bool)[None, :, :, None]
    out = []
    with torch.no_grad():
        for a in range(A):
            own = torch.nn.functional.one_hot(torch.tensor(a), A).float()
            joints = torch.where(eye, own.expand_as(a_onehot)[:, None], a_onehot[:, None])
            out.append(
                learner.critic_forward(
                    batch.state_grid[0], batch.state_vector[0], joints.reshape(-1, K, K * A)
                )
            )
    return torch.stack(out, -1)


@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("model", [SMALL_MLP, ModelConfig(actor="cnn", critic="cnn")])
def test_expected_actor_gradient_is_minus_the_policy_weighted_q(
    shared: bool, model: ModelConfig
) -> None:
    dims = PIL_DIMS if model.actor == "mlp" else ETR_DIMS
    batch = make_batch(dims, b=16)
    batch.action = torch.randint(
        0, A, batch.action.shape, generator=torch.Generator().manual_seed(1)
    )
    learner = make_learner(shared, model, actor_gradient="expected", logit_reg=0.5)
    logits, mask = _logits_and_mask(learner, batch)
    state = learner.generator.get_state()
    m, _ = learner.train_step(batch)
    # the critics after the update are those the actor loss used (the actor step leaves them)
    q_all = _q_all(learner, batch)
    torch.testing.assert_close(
        learner.own_action_q(batch.state_grid[0], batch.state_vector[0],
                             torch.nn.functional.one_hot(batch.action[0], A).float()),
        q_all, rtol=1e-5, atol=1e-6,
    )  # fmt: skip
    pi = torch.softmax(logits.masked_fill(~mask, -1e9), -1)
    expected = -(pi * q_all).sum(-1).mean() + 0.5 * logits.pow(2).mean()
    assert m["actor_loss"] == pytest.approx(float(expected), rel=1e-5, abs=1e-6)
    assert torch.equal(learner.generator.get_state(), state)  # no Gumbel noise drawn


def test_expected_actor_gradient_moves_probability_to_the_best_q() -> None:
    """With the critic fixed, the expected gradient raises pi of the action the critic ranks
    first in every row (it is the exact gradient of sum_a pi(a) Q(a))."""
    batch = make_batch(PIL_DIMS, b=16)
    learner = make_learner(actor_gradient="expected", logit_reg=0.0, actor_lr=0.01)
    learner.critic_optim.param_groups[0]["lr"] = 0.0  # freeze the critics
    q_all = None
    logits0, mask = _logits_and_mask(learner, batch)
    for _ in range(30):
        learner.train_step(batch)
        q_all = _q_all(learner, batch) if q_all is None else q_all
    logits1, _ = _logits_and_mask(learner, batch)
    best = q_all.masked_fill(~mask, -1e9).argmax(-1, keepdim=True)
    p0 = torch.softmax(logits0.masked_fill(~mask, -1e9), -1).gather(-1, best)
    p1 = torch.softmax(logits1.masked_fill(~mask, -1e9), -1).gather(-1, best)
    assert float(p1.mean()) > float(p0.mean()) + 0.05
