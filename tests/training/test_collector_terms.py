"""Training episode statistics with an extra reward term switched on."""

from __future__ import annotations

import numpy as np

from covermarl.buffers.schema import transition_specs
from covermarl.buffers.storage import Storage
from covermarl.env.config import EnvConfig
from covermarl.env.core import CoverageCore
from covermarl.policy import random_allowed_actions
from covermarl.training.collector import Collector

CFG = EnvConfig(
    height=5,
    width=5,
    n_agents=2,
    n_static_obstacles=2,
    max_steps=15,
    extra_rewards=("team_cover",),
    extra_reward_coefs=(0.5,),
)


def test_collector_episode_terms_name_the_extra_term() -> None:
    core = CoverageCore(CFG, num_envs=3)
    storage = Storage(transition_specs(CFG), 64, 3)
    col = Collector(core, storage, [0, 2, 4])
    rng = np.random.default_rng(0)
    done = []
    for _ in range(CFG.max_steps):
        _, eps = col.step(random_allowed_actions(col.obs.mask, rng))
        done += eps
    assert done and all(set(ep.terms) == set(core.reward_terms) for ep in done)
    assert all(ep.terms["team_cover"] > 0 for ep in done)
