"""The transition schema: name -> (shape, dtype) of one stored env step, from an `EnvConfig`.

One copy for storage, collector and batches. Shapes come from the config alone (no core is
built); `tests/buffers/test_schema.py` checks them against `CoverageCore`'s properties.

Per env (k agents, window z, C channels, H x W map, S = 2 + 3k, G = `env.coverage_map`):

| key | shape | dtype |
| --- | --- | --- |
| grid, next_grid | (k, C, z, z) | uint8 |
| vector, next_vector | (k, V + M) | float32 (`env.types.learner_vector`; M = 2 G G or 0) |
| mask, next_mask | (k, 5) | bool |
| state_grid, next_state_grid | (5, H, W) | uint8 |
| state_vector, next_state_vector | (S,) | float32 |
| action | (k,) | int8 |
| reward | (k,) | float32 |
| terminated | (k,) | bool (agent terminated after the step; not the time limit) |
| first | () | bool (the step's observation starts an episode) |
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from covermarl.env.config import EnvConfig
from covermarl.env.types import N_ACTIONS

__all__ = ["ObsDims", "obs_dims", "transition_specs"]


@dataclass(frozen=True)
class ObsDims:
    """Observation shapes of an env config (what networks are built for)."""

    grid_shape: tuple[int, int, int]
    """(C, z, z) of one agent's local window (C = 1 for PIL, 3 for ETR)."""
    vector_dim: int
    """V of one agent's local vector (2 for PIL, 4 for ETR)."""
    state_shape: tuple[int, int, int]
    """(5, H, W) of the global state grid."""
    state_vector_dim: int
    """S = 2 + 3k."""
    n_agents: int
    """k."""
    n_actions: int = N_ACTIONS
    """A."""
    coverage_map_dim: int = 0
    """M = 2 G G floats of one agent's flattened `Observation.coverage_map` (0 when off)."""

    @property
    def learner_vector_dim(self) -> int:
        """V + M: width of `covermarl.env.types.learner_vector`, the vector input of actors
        and local critics."""
        return self.vector_dim + self.coverage_map_dim


def obs_dims(env: EnvConfig) -> ObsDims:
    """Observation shapes of `env` (the same as `CoverageCore(env)`'s shape properties)."""
    pil = env.observation == "pil"
    return ObsDims(
        grid_shape=(1 if pil else 3, env.window, env.window),
        vector_dim=2 if pil else 4,
        state_shape=(5, env.height, env.width),
        state_vector_dim=2 + 3 * env.n_agents,
        n_agents=env.n_agents,
        coverage_map_dim=2 * env.coverage_map**2,
    )


def transition_specs(env: EnvConfig) -> dict[str, tuple[tuple[int, ...], Any]]:
    """Replay `Storage` specs of one transition of `env` (see the module table)."""
    d = obs_dims(env)
    k = d.n_agents
    g, v = (k, *d.grid_shape), (k, d.learner_vector_dim)
    sg, sv = d.state_shape, (d.state_vector_dim,)
    return {
        "grid": (g, np.uint8),
        "vector": (v, np.float32),
        "mask": ((k, N_ACTIONS), np.bool_),
        "state_grid": (sg, np.uint8),
        "state_vector": (sv, np.float32),
        "action": ((k,), np.int8),
        "reward": ((k,), np.float32),
        "terminated": ((k,), np.bool_),
        "next_grid": (g, np.uint8),
        "next_vector": (v, np.float32),
        "next_mask": ((k, N_ACTIONS), np.bool_),
        "next_state_grid": (sg, np.uint8),
        "next_state_vector": (sv, np.float32),
        "first": ((), np.bool_),
    }
