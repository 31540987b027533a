"""The one interface every controller acts through: planners and learned actors alike."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from covermarl.env.types import Observation, World


@runtime_checkable
class Policy(Protocol):
    """Maps a batch observation to actions (E,k) int64 inside `obs.mask`.

    A policy keeps whatever per-env state it needs and resets an env's state where
    `obs.first` is True. Centralized planners may read `world` (the core's raw state);
    decentralized ones must only use `obs.grid`, `obs.vector`, `obs.mask` and (when
    `EnvConfig.coverage_map` is on) `obs.coverage_map`.
    """

    name: str

    def act(self, obs: Observation, world: World) -> np.ndarray:
        """Actions (E,k) int64 for the batch."""
        ...


def random_allowed_actions(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(E,k) int64 actions, each uniform over its allowed actions in `mask` (E,k,5) bool.

    The warm-up actions of training and the tests' random rollouts. (`RandomPlanner` keeps
    its own draw: its key stream defines the published random-baseline figures.)
    """
    u = rng.random(mask.shape)
    u[~mask] = -1.0
    return u.argmax(-1).astype(np.int64)
