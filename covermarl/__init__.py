"""covermarl: multi-agent coverage path planning with reinforcement learning."""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"


def parallel_env(render_mode: str | None = None, **config: Any) -> Any:
    """A PettingZoo `ParallelEnv`; keyword arguments are `EnvConfig` fields."""
    from covermarl.env.pettingzoo import CoverageParallelEnv

    return CoverageParallelEnv(render_mode=render_mode, **config)
