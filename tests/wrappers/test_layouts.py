"""The adapters' observation layouts (`covermarl.wrappers.layouts`), without any extra: the
flat vector (SB3, RLlib's `"observations"`) is the PettingZoo `"observation"` then the
`"coverage_map"` raveled, i.e. the window then `learner_vector`, and RLlib's masked dict
(what `CoverageMultiAgentEnv` returns) lies in its space with and without the minimap."""

from __future__ import annotations

import numpy as np
import pytest

import covermarl
from covermarl.env.core import CoverageCore
from covermarl.env.types import N_ACTIONS, learner_vector
from covermarl.wrappers.layouts import (
    flat_observation,
    flat_observation_space,
    rllib_observation_space,
    rllib_observations,
)

FIELDS = {"height": 6, "width": 6, "n_static_obstacles": 4, "n_agents": 2, "max_steps": 15}


@pytest.mark.parametrize("g", [0, 3, 5])
@pytest.mark.parametrize("observation", ["etr", "pil"])
def test_flat_and_rllib_layouts_follow_the_pettingzoo_keys(g: int, observation: str) -> None:
    env = covermarl.parallel_env(**FIELDS, window=3, observation=observation, coverage_map=g)
    pz_space = env.observation_space("agent_0")
    assert ("coverage_map" in pz_space.spaces) == (g > 0)
    flat_space = flat_observation_space(pz_space)
    width = pz_space["observation"].shape[0] + 2 * g * g
    assert flat_space.shape == (width,) and flat_space.dtype == np.float32
    box = pz_space["observation"]
    np.testing.assert_array_equal(flat_space.high[: box.shape[0]], box.high)
    np.testing.assert_array_equal(flat_space.low, np.zeros(width, np.float32))
    if g:  # the minimap's bounds are the PettingZoo coverage_map Box's
        np.testing.assert_array_equal(flat_space.high[box.shape[0] :], np.ones(2 * g * g))
    space = rllib_observation_space(pz_space)
    assert set(space.spaces) == {"observations", "action_mask"}
    assert space["action_mask"].shape == (N_ACTIONS,)
    assert space["action_mask"].dtype == np.float32

    # the same map and starts in a bare core: the learners' vector of the same step
    core = CoverageCore(env.config, num_envs=1, autoreset=False)
    rng = np.random.default_rng(g)
    obs, _ = env.reset(seed=7)
    core_obs = core.reset(7)
    for _ in range(FIELDS["max_steps"]):
        converted = rllib_observations(obs)
        assert set(converted) == set(obs)
        for agent, o in obs.items():
            i = int(agent.split("_")[1])
            flat = flat_observation(o)
            assert flat.dtype == np.float32 and flat_space.contains(flat)
            grid = core_obs.grid[0, i].ravel()
            np.testing.assert_array_equal(flat[: grid.size], grid)
            np.testing.assert_array_equal(flat[grid.size :], learner_vector(core_obs)[0, i])
            np.testing.assert_array_equal(converted[agent]["observations"], flat)
            np.testing.assert_array_equal(converted[agent]["action_mask"], o["action_mask"])
            assert space.contains(converted[agent])
        actions = {a: int(rng.choice(np.flatnonzero(o["action_mask"]))) for a, o in obs.items()}
        obs, *_ = env.step(actions)
        full = np.full((1, FIELDS["n_agents"]), 4, dtype=np.int64)
        for a, act in actions.items():
            full[0, int(a.split("_")[1])] = act
        core_obs = core.step(full).obs
        if not env.agents:
            break
