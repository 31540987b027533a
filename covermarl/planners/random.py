"""Uniform random planner.

Knowledge: only the action mask (`obs.mask`). Each agent picks uniformly among its allowed
actions (NoOp included) with a seeded NumPy Generator, vectorized over the batch. Stateless
apart from the generator, so a new episode needs no reset.
"""

from __future__ import annotations

import numpy as np

from covermarl.env.config import EnvConfig
from covermarl.env.types import Observation, World


class RandomPlanner:
    """Uniform over the unmasked actions of each agent (see the module docstring)."""

    name = "random"

    def __init__(self, env_config: EnvConfig, seed: int = 0) -> None:
        if not isinstance(env_config, EnvConfig):
            raise TypeError(f"env_config must be an EnvConfig, got {type(env_config).__name__}")
        self.config = env_config
        self.rng = np.random.default_rng(int(seed))

    def act(self, obs: Observation, world: World) -> np.ndarray:
        """Actions (E,k) int64, each uniform over that agent's allowed actions."""
        # a uniform key per action, zero where masked: the argmax is uniform over the allowed
        keys = self.rng.random(obs.mask.shape) + 1e-12
        return np.argmax(np.where(obs.mask, keys, 0.0), axis=-1).astype(np.int64)
