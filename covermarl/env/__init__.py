"""The coverage environment: config, batched core, PettingZoo adapter."""

from covermarl.env.config import EnvConfig, load_env_preset
from covermarl.env.core import CoverageCore, EnvStateError
from covermarl.env.types import (
    ACTION_NAMES,
    N_ACTIONS,
    NOOP,
    REWARD_TERMS,
    Observation,
    StepResult,
    World,
)

__all__ = [
    "ACTION_NAMES",
    "NOOP",
    "N_ACTIONS",
    "REWARD_TERMS",
    "CoverageCore",
    "EnvConfig",
    "EnvStateError",
    "Observation",
    "StepResult",
    "World",
    "load_env_preset",
]
