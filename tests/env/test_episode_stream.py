"""The episode stream is pinned: the same seed gives the same maps, starts, obstacle walks and
outcomes as the core before the December 2026 speed work (commit 596cb1f, the one behind the
recorded results in docs/results.md and README).

Speed work on the core must keep these digests. A deliberate change of the stream (a new
hash, a rule fix) updates them and says so in its commit, since every recorded figure then
needs a rerun. Only integer and boolean arrays are hashed, so the digests do not depend on
the platform's floating-point library (rewards are checked term by term in test_rules.py).
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from covermarl.env import CoverageCore, EnvConfig
from covermarl.env.config import load_env_preset

BATTERY = EnvConfig(
    height=6,
    width=7,
    n_static_obstacles=6,
    n_agents=4,
    n_dynamic_obstacles=3,
    max_steps=30,
    battery_capacity=2.0,
    window=5,
)


def stream_digest(cfg: EnvConfig, steps: int = 120, num_envs: int = 8, seed: int = 0) -> str:
    """sha256 (16 hex digits) of `steps` random allowed steps: observations, masks, state,
    positions, events and episode ends."""
    core = CoverageCore(cfg, num_envs)
    obs = core.reset(seed)
    rng = np.random.default_rng(seed)
    h = hashlib.sha256()
    for _ in range(steps):
        actions = (rng.random(obs.mask.shape) * obs.mask).argmax(-1)
        r = core.step(actions)
        obs = r.obs
        arrays = (obs.grid, obs.mask, obs.state_grid, core.world.agent_pos, core.world.dyn_pos,
                  r.moved, r.collided, r.near_obstacle, r.depleted, r.done_idx)  # fmt: skip
        for a in arrays:
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("paper-10x10", "a677f84bd357cd2c"),
        ("paper-20x20", "d7499174f4a4480e"),
        ("warehouse-20x20", "e1194de2869a4b09"),
        ("battery", "32867d0e00a6e848"),
    ],
)
def test_episode_stream_is_unchanged(name: str, expected: str) -> None:
    cfg = BATTERY if name == "battery" else load_env_preset(name)
    assert stream_digest(cfg) == expected
