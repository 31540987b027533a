"""The transition schema comes from the env config alone and matches the core's shapes."""

from __future__ import annotations

import numpy as np
import pytest

from covermarl.buffers.schema import obs_dims, transition_specs
from covermarl.env.config import EnvConfig
from covermarl.env.core import CoverageCore
from covermarl.env.types import learner_vector


@pytest.mark.parametrize("observation", ["pil", "etr"])
@pytest.mark.parametrize(("h", "w", "k", "z", "g"), [(5, 6, 2, 3, 0), (10, 10, 3, 9, 0),
                                                     (10, 10, 3, 9, 3)])  # fmt: skip
def test_schema_matches_the_core(observation: str, h: int, w: int, k: int, z: int, g: int) -> None:
    cfg = EnvConfig(height=h, width=w, n_agents=k, window=z, observation=observation,
                    n_static_obstacles=2, n_dynamic_obstacles=1, coverage_map=g)  # fmt: skip
    core = CoverageCore(cfg, num_envs=2)
    d = obs_dims(cfg)
    assert (d.grid_shape, d.vector_dim) == (core.grid_shape, core.vector_dim)
    assert (d.state_shape, d.state_vector_dim) == (core.state_shape, core.state_vector_dim)
    obs = core.reset([0, 2])
    res = core.step(np.full((2, k), 4))
    nxt = res.next_obs()
    row = {
        "grid": obs.grid, "vector": learner_vector(obs), "mask": obs.mask,
        "state_grid": obs.state_grid, "state_vector": obs.state_vector,
        "action": np.zeros((2, k), np.int8), "reward": res.reward,
        "terminated": res.agent_terminated, "next_grid": nxt.grid,
        "next_vector": learner_vector(nxt),
        "next_mask": nxt.mask, "next_state_grid": nxt.state_grid,
        "next_state_vector": nxt.state_vector, "first": obs.first,
    }  # fmt: skip
    specs = transition_specs(cfg)
    assert specs["vector"][0] == (k, d.vector_dim + 2 * g * g)
    assert set(specs) == set(row)
    for key, (shape, dtype) in specs.items():
        assert row[key].shape == (2, *shape), key
        assert row[key].dtype == np.dtype(dtype), key


@pytest.mark.parametrize("observation", ["pil", "etr"])
def test_learner_vector_is_the_vector_then_the_flattened_coverage_map(observation: str) -> None:
    off = EnvConfig(height=7, width=5, n_agents=3, window=3, observation=observation,
                    n_static_obstacles=3)  # fmt: skip
    obs = CoverageCore(off, num_envs=2).reset([0, 2])
    d = obs_dims(off)
    assert d.coverage_map_dim == 0 and d.learner_vector_dim == d.vector_dim
    assert learner_vector(obs) is obs.vector  # off: the very same array, nothing changes
    on = off.replace(coverage_map=5)
    core = CoverageCore(on, num_envs=2)
    core.reset([0, 2])
    obs = core.step(np.random.default_rng(0).integers(0, 4, (2, 3))).obs
    d = obs_dims(on)
    assert d.coverage_map_dim == 2 * 5 * 5 and d.vector_dim == core.vector_dim
    v = learner_vector(obs)
    assert v.shape == (2, 3, d.learner_vector_dim) and v.dtype == np.float32
    np.testing.assert_array_equal(v[..., : d.vector_dim], obs.vector)
    for e in range(2):
        for i in range(3):  # channel-major: the covered fractions, then the free ones
            cmap = obs.coverage_map[e, i]
            want = np.concatenate([cmap[0].ravel(), cmap[1].ravel()])
            np.testing.assert_array_equal(v[e, i, d.vector_dim :], want)
    assert (v[..., d.vector_dim :] > 0).any()
