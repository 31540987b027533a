"""The TorchRL env: TorchRL's spec check, then a few hundred frames of TorchRL's own PPO
pieces (collector, masked categorical actor, ClipPPOLoss with GAE). Skipped without the
`torchrl` extra (installed by `dev`, so CI runs them)."""

from __future__ import annotations

from typing import Any

import pytest
import torch

pytest.importorskip("torchrl", reason="needs the torchrl extra: pip install '.[torchrl]'")
pytest.importorskip("tensordict", reason="needs the torchrl extra: pip install '.[torchrl]'")

from tensordict.nn import TensorDictModule
from torch import nn
from torchrl import collectors
from torchrl.envs.utils import check_env_specs
from torchrl.modules import MaskedCategorical, ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from covermarl.wrappers.torchrl_env import torchrl_env

FIELDS = {"height": 5, "width": 5, "n_static_obstacles": 3, "n_agents": 2, "max_steps": 20}
OBS = ("agent", "observation", "observation")
CMAP = ("agent", "observation", "coverage_map")


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


def _masked_actor(env: Any, logits: TensorDictModule, **kwargs: Any) -> ProbabilisticActor:
    """A categorical actor over `logits` that never samples a masked action."""
    if kwargs.get("return_log_prob"):
        kwargs.setdefault("log_prob_key", ("agent", "sample_log_prob"))
    return ProbabilisticActor(
        logits,
        in_keys={"logits": ("agent", "logits"), "mask": ("agent", "action_mask")},
        out_keys=[("agent", "action")],
        distribution_class=MaskedCategorical,
        spec=env.full_action_spec["agent", "action"],
        **kwargs,
    )


def test_specs_infos_and_masks() -> None:
    env = torchrl_env(**FIELDS, seed=0)
    check_env_specs(env, seed=0)
    td = env.reset()
    assert td[OBS].shape == (2, 3 * 5 * 5 + 4)
    assert td["agent", "action_mask"].dtype == torch.bool
    info = td["agent", "info"]
    assert set(info.keys()) == {
        "reward_cover",
        "reward_overlap",
        "reward_energy",
        "reward_collision",
        "coverage",
        "battery",
    }
    rollout = env.rollout(25, break_when_any_done=False)  # random actions inside the masks
    assert rollout["next", "agent", "reward"].shape == (25, 2, 1)


def test_torchrl_ppo_runs_a_few_hundred_frames() -> None:
    torch.manual_seed(0)
    env = torchrl_env(**FIELDS, seed=0)
    dim = env.observation_spec[OBS].shape[-1]
    logits = TensorDictModule(
        nn.Sequential(nn.Linear(dim, 32), nn.Tanh(), nn.Linear(32, 5)),
        in_keys=[OBS],
        out_keys=[("agent", "logits")],
    )
    actor = _masked_actor(env, logits, return_log_prob=True)
    critic = TensorDictModule(
        nn.Sequential(nn.Linear(dim, 32), nn.Tanh(), nn.Linear(32, 1)),
        in_keys=[OBS],
        out_keys=[("agent", "state_value")],
    )
    loss = ClipPPOLoss(actor, critic)
    loss.set_keys(
        reward=("agent", "reward"),
        action=("agent", "action"),
        sample_log_prob=("agent", "sample_log_prob"),
        value=("agent", "state_value"),
        done=("agent", "done"),
        terminated=("agent", "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4)
    # `Collector` in torchrl >= 0.11, `SyncDataCollector` before
    make = getattr(collectors, "Collector", None) or collectors.SyncDataCollector
    collector = make(env, actor, frames_per_batch=100, total_frames=300)
    frames = 0
    for batch in collector:
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params)
        out = loss(batch)
        total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
        assert torch.isfinite(total)
        optim.zero_grad()
        total.backward()
        optim.step()
        # every action the actor took was allowed
        taken = batch["agent", "action"]
        mask = batch["agent", "action_mask"]
        assert mask.gather(-1, taken.unsqueeze(-1)).all()
        frames += batch.numel()
    collector.shutdown()
    assert frames == 300


def test_coverage_map_specs_match_the_data_and_a_collector_runs() -> None:
    """With `coverage_map` = G the PettingZoo `"coverage_map"` key reaches TorchRL as
    `("agent", "observation", "coverage_map")` (k, 2, G, G) float32 in [0, 1]; an actor
    reading it beside the flat observation collects a few batches inside the masks."""
    torch.manual_seed(0)
    env = torchrl_env(**FIELDS, coverage_map=3, seed=0)
    check_env_specs(env, seed=0)
    spec = env.observation_spec[CMAP]
    assert spec.shape == (2, 2, 3, 3) and spec.dtype == torch.float32
    assert torch.equal(spec.space.low, torch.zeros(2, 2, 3, 3))
    assert torch.equal(spec.space.high, torch.ones(2, 2, 3, 3))
    assert env.observation_spec[OBS].shape == (2, 3 * 5 * 5 + 4)  # the window + vector only
    rollout = env.rollout(30, break_when_any_done=False)
    cmap = rollout["next", *CMAP]
    assert cmap.shape == (30, 2, 2, 3, 3)
    assert spec.is_in(rollout[CMAP][0]) and all(spec.is_in(c) for c in cmap)
    covered, free = cmap[:, :, 0], cmap[:, :, 1]
    assert (covered <= free + 1e-6).all() and covered.sum() > 0 and free.sum() > 0
    # the minimap follows the agents: it is not the same in every step
    assert not torch.equal(cmap[0], cmap[-1])

    dim = env.observation_spec[OBS].shape[-1] + 2 * 3 * 3
    net = nn.Sequential(nn.Linear(dim, 32), nn.Tanh(), nn.Linear(32, 5))
    logits = TensorDictModule(
        lambda flat, minimap: net(torch.cat([flat, minimap.flatten(-3)], dim=-1)),
        in_keys=[OBS, CMAP],
        out_keys=[("agent", "logits")],
    )
    actor = _masked_actor(env, logits)
    make = getattr(collectors, "Collector", None) or collectors.SyncDataCollector
    collector = make(env, actor, frames_per_batch=40, total_frames=120)
    frames = 0
    for batch in collector:
        assert batch[CMAP].shape == (40, 2, 2, 3, 3)
        taken = batch["agent", "action"]
        assert batch["agent", "action_mask"].gather(-1, taken.unsqueeze(-1)).all()
        frames += batch.numel()
    collector.shutdown()
    assert frames == 120
