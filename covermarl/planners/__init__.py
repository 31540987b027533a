"""Classical coverage planners behind the `covermarl.policy.Policy` interface.

| name | module | knowledge |
| --- | --- | --- |
| `random` | `random.py` | the action mask only |
| `greedy` | `greedy.py` | full map, visits, agent and dynamic-obstacle cells (centralized) |
| `frontier` | `frontier.py` | cells sensed by any agent so far + shared visits (cooperative) |
| `darp` | `darp.py`, `stc.py`, `team_paths.py` | full static map, starts; DARP + STC paths |

Every planner keeps per-env state, resets it where `obs.first` is True, and only returns
actions its mask allows. `make_planner(name, env_config, seed, **options)` builds one by name;
`planner_option_names(name)` lists the keyword options its class takes.
"""

from __future__ import annotations

import inspect
from typing import Any

from covermarl.env.config import EnvConfig
from covermarl.planners.bounds import MakespanBound, makespan_lower_bound, map_lower_bound
from covermarl.planners.darp import DarpPlanner, darp_plan, darp_regions
from covermarl.planners.frontier import FrontierPlanner
from covermarl.planners.greedy import GreedyPlanner
from covermarl.planners.random import RandomPlanner
from covermarl.planners.stc import stc_path
from covermarl.policy import Policy

PLANNERS = ("random", "greedy", "frontier", "darp")
"""Names `make_planner` accepts."""

_CLASSES: dict[str, type] = {
    "random": RandomPlanner,
    "greedy": GreedyPlanner,
    "frontier": FrontierPlanner,
    "darp": DarpPlanner,
}


def planner_option_names(name: str) -> tuple[str, ...]:
    """The keyword options the class of planner `name` takes (what `make_planner` passes on):
    its `__init__` parameters other than `env_config` and `seed`, in signature order. Unknown
    names raise ValueError listing the planners."""
    if name not in _CLASSES:
        raise ValueError(f"unknown planner {name!r}; planners: {', '.join(PLANNERS)}")
    params = inspect.signature(_CLASSES[name]).parameters  # the class's: __init__ minus self
    return tuple(p for p in params if p not in ("env_config", "seed"))


def make_planner(name: str, env_config: EnvConfig, seed: int = 0, **options: Any) -> Policy:
    """The planner called `name` (one of `PLANNERS`) for envs of `env_config`; `seed` seeds
    its random choices; `options` go to its class (e.g. `team_kicks` of `DarpPlanner`).
    Unknown names raise ValueError listing the planners."""
    if name not in _CLASSES:
        raise ValueError(f"unknown planner {name!r}; planners: {', '.join(PLANNERS)}")
    planner: Policy = _CLASSES[name](env_config, seed=seed, **options)
    return planner


__all__ = [
    "PLANNERS",
    "DarpPlanner",
    "FrontierPlanner",
    "GreedyPlanner",
    "MakespanBound",
    "RandomPlanner",
    "darp_plan",
    "darp_regions",
    "make_planner",
    "makespan_lower_bound",
    "map_lower_bound",
    "planner_option_names",
    "stc_path",
]
