"""RLlib `MultiAgentEnv` of the coverage environment and its registration (extra `rllib`).

`CoverageMultiAgentEnv(env_config)`: the PettingZoo env's agents, actions and rewards, with
each observation in the layout of RLlib's action-masking example module
(`ray.rllib.examples.rl_modules.classes.action_masking_rlm`):
`{"observations": (C*z*z + V + M,) float32, "action_mask": (5,) float32}`, where with
`coverage_map` = G the PettingZoo `"coverage_map"` (2, G, G) follows the `"observation"`
raveled (M = 2 G G, 0 when off; the layouts, and why, in `covermarl.wrappers.layouts`).
`env_config` is a dict: an optional `"preset"` (name or YAML path) plus `EnvConfig` fields.
`register_rllib_env()` registers it with Ray Tune as `"covermarl_coverage"`, so
`PPOConfig().environment("covermarl_coverage", env_config={...})` builds it in every env runner.
"""

from __future__ import annotations

from typing import Any

import covermarl
from covermarl.wrappers import missing_extra
from covermarl.wrappers.layouts import rllib_observation_space, rllib_observations

try:
    from ray.rllib.env.multi_agent_env import MultiAgentEnv
    from ray.rllib.utils.typing import MultiAgentDict
    from ray.tune.registry import register_env
except ImportError as err:  # pragma: no cover - depends on the install
    raise missing_extra("rllib", "covermarl.wrappers.rllib_env", err) from err

ENV_NAME = "covermarl_coverage"


class CoverageMultiAgentEnv(MultiAgentEnv):
    """RLlib multi-agent face of `CoverageParallelEnv` (module docstring)."""

    def __init__(self, env_config: dict[str, Any] | None = None) -> None:
        super().__init__()
        fields = dict(env_config or {})
        preset = fields.pop("preset", None)
        self.par_env = covermarl.parallel_env(preset, **fields)
        self.possible_agents = list(self.par_env.possible_agents)
        self.agents = list(self.possible_agents)
        space = rllib_observation_space(self.par_env.observation_space(self.possible_agents[0]))
        self.observation_spaces = dict.fromkeys(self.possible_agents, space)
        self.action_spaces = {a: self.par_env.action_space(a) for a in self.possible_agents}

    # RLlib's own annotation of reset contradicts gymnasium.Env's (dict keys): theirs is kept
    def reset(  # type: ignore[override]
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[MultiAgentDict, MultiAgentDict]:
        """As `CoverageParallelEnv.reset`, observations converted."""
        obs, infos = self.par_env.reset(seed=seed, options=options)
        self.agents = list(self.par_env.agents)
        return rllib_observations(obs), dict(infos)

    def step(self, action_dict: MultiAgentDict) -> tuple[Any, Any, Any, Any, Any]:
        """As `CoverageParallelEnv.step` (actions for the live agents), with RLlib's
        `"__all__"` keys: the episode ends for everyone at once, so both flags are the env's."""
        obs, rewards, term, trunc, infos = self.par_env.step(action_dict)
        self.agents = list(self.par_env.agents)
        ended = not self.agents
        term["__all__"] = ended and all(term.values())
        trunc["__all__"] = ended and not term["__all__"]
        return rllib_observations(obs), rewards, term, trunc, infos


def register_rllib_env(name: str = ENV_NAME) -> str:
    """Register `CoverageMultiAgentEnv` with Ray Tune under `name`; returns `name`."""
    register_env(name, lambda cfg: CoverageMultiAgentEnv(dict(cfg)))
    return name
