"""Observation layouts the adapters share, built from the PettingZoo env's per-agent
observation dicts (`CoverageParallelEnv`); no library beyond gymnasium, so they are tested
without the extras.

- flat: `(C*z*z + V + M,)` float32 = the PettingZoo `"observation"` (window channel-major,
  then the vector), then with `coverage_map` = G its `"coverage_map"` `(2, G, G)` raveled
  (M = 2 G G; M = 0 when off): the window followed by `covermarl.env.types.learner_vector`,
  what covermarl's learners read. The SB3 `VecEnv` and RLlib's `"observations"` use it.
- RLlib's masked dict (`ray.rllib.examples.rl_modules.classes.action_masking_rlm`):
  `{"observations": flat, "action_mask": (5,) float32}`. The minimap goes inside
  `"observations"` rather than under a key of its own because that module hands only
  `"observations"` to its encoder (any other key would never reach the network).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from covermarl.env.types import N_ACTIONS


def flat_observation_space(space: spaces.Dict) -> spaces.Box:
    """The flat `Box` of a PettingZoo observation space (module doc): the `"observation"`
    Box, followed by the `"coverage_map"` Box's bounds raveled when the space has one."""
    box = space["observation"]
    assert isinstance(box, spaces.Box)
    if "coverage_map" not in space.spaces:
        return box
    cmap = space["coverage_map"]
    assert isinstance(cmap, spaces.Box)
    low = np.concatenate([box.low, cmap.low.ravel()]).astype(np.float32)
    high = np.concatenate([box.high, cmap.high.ravel()]).astype(np.float32)
    return spaces.Box(low, high, dtype=np.float32)


def flat_observation(obs: Mapping[str, np.ndarray]) -> np.ndarray:
    """One agent's PettingZoo observation dict -> its flat (C*z*z + V + M,) float32 vector."""
    if "coverage_map" not in obs:
        return np.asarray(obs["observation"], dtype=np.float32)
    return np.concatenate([obs["observation"], obs["coverage_map"].ravel()]).astype(np.float32)


def rllib_observation_space(space: spaces.Dict) -> spaces.Dict:
    """RLlib's masked-dict space (module doc) of a PettingZoo observation space."""
    return spaces.Dict(
        {
            "observations": flat_observation_space(space),
            "action_mask": spaces.Box(0.0, 1.0, (N_ACTIONS,), dtype=np.float32),
        }
    )


# keys typed Any: RLlib's MultiAgentDict keys are `Hashable | str` (dicts are invariant)
def rllib_observations(
    obs: Mapping[str, Mapping[str, np.ndarray]],
) -> dict[Any, dict[str, np.ndarray]]:
    """{agent: PettingZoo observation dict} -> {agent: RLlib masked dict} (module doc)."""
    return {
        a: {
            "observations": flat_observation(o),
            "action_mask": o["action_mask"].astype(np.float32),
        }
        for a, o in obs.items()
    }
