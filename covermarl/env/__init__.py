"""The coverage environment: config, batched core, PettingZoo adapter."""

from covermarl.env.config import EnvConfig, load_env_config, load_env_preset
from covermarl.env.core import CoverageCore, EnvStateError, SeedError
from covermarl.env.mapfiles import MapData, MapError, MapWarning, load_map, read_map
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
    "MapData",
    "MapError",
    "MapWarning",
    "Observation",
    "SeedError",
    "StepResult",
    "World",
    "load_env_config",
    "load_env_preset",
    "load_map",
    "read_map",
]
