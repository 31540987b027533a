"""RLlib `MultiAgentEnv` of the coverage environment and its registration (extra `rllib`).

`CoverageMultiAgentEnv(env_config)`: the PettingZoo env's agents, actions and rewards, with
each observation in the layout of RLlib's action-masking example module
(`ray.rllib.examples.rl_modules.classes.action_masking_rlm`): `{"observations": (C*z*z + V,)
float32, "action_mask": (5,) float32}`. `env_config` is a dict: an optional `"preset"` (name or
YAML path) plus `EnvConfig` fields. `register_rllib_env()` registers it with Ray Tune as
`"covermarl_coverage"`, so `PPOConfig().environment("covermarl_coverage", env_config={...})`
builds it in every env runner.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

import covermarl
from covermarl.env.types import N_ACTIONS
from covermarl.wrappers import missing_extra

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
        inner = self.par_env.observation_space(self.possible_agents[0])["observation"]
        space = spaces.Dict(
            {
                "observations": inner,
                "action_mask": spaces.Box(0.0, 1.0, (N_ACTIONS,), dtype=np.float32),
            }
        )
        self.observation_spaces = dict.fromkeys(self.possible_agents, space)
        self.action_spaces = {a: self.par_env.action_space(a) for a in self.possible_agents}

    @staticmethod
    def _convert(obs: dict[str, dict[str, np.ndarray]]) -> MultiAgentDict:
        return {
            a: {
                "observations": o["observation"],
                "action_mask": o["action_mask"].astype(np.float32),
            }
            for a, o in obs.items()
        }

    # RLlib's own annotation of reset contradicts gymnasium.Env's (dict keys): theirs is kept
    def reset(  # type: ignore[override]
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[MultiAgentDict, MultiAgentDict]:
        """As `CoverageParallelEnv.reset`, observations converted."""
        obs, infos = self.par_env.reset(seed=seed, options=options)
        self.agents = list(self.par_env.agents)
        return self._convert(obs), dict(infos)

    def step(self, action_dict: MultiAgentDict) -> tuple[Any, Any, Any, Any, Any]:
        """As `CoverageParallelEnv.step` (actions for the live agents), with RLlib's
        `"__all__"` keys: the episode ends for everyone at once, so both flags are the env's."""
        obs, rewards, term, trunc, infos = self.par_env.step(action_dict)
        self.agents = list(self.par_env.agents)
        ended = not self.agents
        term["__all__"] = ended and all(term.values())
        trunc["__all__"] = ended and not term["__all__"]
        return self._convert(obs), rewards, term, trunc, infos


def register_rllib_env(name: str = ENV_NAME) -> str:
    """Register `CoverageMultiAgentEnv` with Ray Tune under `name`; returns `name`."""
    register_env(name, lambda cfg: CoverageMultiAgentEnv(dict(cfg)))
    return name
