"""The transition schema comes from the env config alone and matches the core's shapes."""

from __future__ import annotations

import numpy as np
import pytest

from covermarl.buffers.schema import obs_dims, transition_specs
from covermarl.env.config import EnvConfig
from covermarl.env.core import CoverageCore


@pytest.mark.parametrize("observation", ["pil", "etr"])
@pytest.mark.parametrize(("h", "w", "k", "z"), [(5, 6, 2, 3), (10, 10, 3, 9)])
def test_schema_matches_the_core(observation: str, h: int, w: int, k: int, z: int) -> None:
    cfg = EnvConfig(height=h, width=w, n_agents=k, window=z, observation=observation,
                    n_static_obstacles=2, n_dynamic_obstacles=1)  # fmt: skip
    core = CoverageCore(cfg, num_envs=2)
    d = obs_dims(cfg)
    assert (d.grid_shape, d.vector_dim) == (core.grid_shape, core.vector_dim)
    assert (d.state_shape, d.state_vector_dim) == (core.state_shape, core.state_vector_dim)
    obs = core.reset([0, 2])
    res = core.step(np.full((2, k), 4))
    nxt = res.next_obs()
    row = {
        "grid": obs.grid, "vector": obs.vector, "mask": obs.mask,
        "state_grid": obs.state_grid, "state_vector": obs.state_vector,
        "action": np.zeros((2, k), np.int8), "reward": res.reward,
        "terminated": res.agent_terminated, "next_grid": nxt.grid, "next_vector": nxt.vector,
        "next_mask": nxt.mask, "next_state_grid": nxt.state_grid,
        "next_state_vector": nxt.state_vector, "first": obs.first,
    }  # fmt: skip
    specs = transition_specs(cfg)
    assert set(specs) == set(row)
    for key, (shape, dtype) in specs.items():
        assert row[key].shape == (2, *shape), key
        assert row[key].dtype == np.dtype(dtype), key
