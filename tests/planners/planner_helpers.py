"""Shared helpers of the planner tests: run a planner on a core and record what happened."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covermarl.env import CoverageCore, EnvConfig
from covermarl.policy import Policy


@dataclass
class Rollout:
    """What a rollout saw: steps (E,) to 100% coverage (-1 = never), final coverage (E,),
    agent-agent collisions and any masked action picked."""

    steps_to_full: np.ndarray
    coverage: np.ndarray
    collisions: int
    masked_actions: int


def rollout(policy: Policy, config: EnvConfig, seeds: list[int], steps: int) -> Rollout:
    """Run `policy` for `steps` steps on a core of len(seeds) envs without auto-reset."""
    core = CoverageCore(config, len(seeds), autoreset=False)
    obs = core.reset(seeds)
    full = np.full(len(seeds), -1)
    collisions = masked = 0
    for t in range(steps):
        actions = policy.act(obs, core.world)
        assert actions.shape == (len(seeds), config.n_agents)
        assert actions.dtype == np.int64
        masked += int((~np.take_along_axis(obs.mask, actions[..., None], -1)).sum())
        res = core.step(actions)
        collisions += int(res.collided.sum())
        newly = (core.world.covered == core.world.free_cells) & (full < 0)
        full[newly] = t + 1
        obs = res.obs
    return Rollout(full, core.world.coverage.copy(), collisions, masked)


def lower_bound(core_free: np.ndarray, k: int) -> np.ndarray:
    """(E,) ceil((free - k) / k), the makespan lower bound."""
    return np.ceil((core_free - k) / k).astype(np.int64)
