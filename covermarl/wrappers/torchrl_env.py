"""TorchRL env of the coverage environment (extra `torchrl`): TorchRL's own
`PettingZooWrapper` over `CoverageParallelEnv`.

The agents form one group `"agent"` (stacked along a dim of size k); each has
`("agent", "observation", "observation")` (C*z*z + V,) float32 (with `coverage_map` = G
also `("agent", "observation", "coverage_map")` (2, G, G) float32 in [0, 1], the PettingZoo
key of that name), `("agent", "action_mask")` (5,) bool (`use_mask=True`: TorchRL also
masks the action spec), `("agent", "action")` an integer (`categorical_actions=True`),
`("agent", "info", ...)` the env's flat infos (one float each: `reward_cover` ...
`battery`), and `("agent", "mask")` False for an agent whose battery ran out. The episode
is done when every agent is (`done_on_any=False`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import covermarl
from covermarl.wrappers import missing_extra

try:
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
except ImportError as err:  # pragma: no cover - depends on the install
    raise missing_extra("torchrl", "covermarl.wrappers.torchrl_env", err) from err


def torchrl_env(
    preset: str | Path | None = None, *, device: str = "cpu", seed: int | None = None, **fields: Any
) -> PettingZooWrapper:
    """A TorchRL `EnvBase` (TorchRL's `PettingZooWrapper`) over
    `covermarl.parallel_env(preset, **fields)`; `seed` seeds its first reset."""
    env = PettingZooWrapper(
        covermarl.parallel_env(preset, **fields),
        use_mask=True,
        categorical_actions=True,
        done_on_any=False,
        device=device,
    )
    if seed is not None:
        env.set_seed(seed)
    return env
