"""covermarl.algos: the learners (`LEARNERS`, by `algo.name`) and their shared pieces.

`base` is the `Learner` protocol, `maddpg` discrete MADDPG with its config, `gumbel` the
masked Gumbel-softmax helpers, `ppo` MAPPO / IPPO (on-policy). A new algorithm adds its
module and one entry here.
"""

from __future__ import annotations

from typing import Any

from covermarl.algos.maddpg import MADDPG
from covermarl.algos.ppo import IPPOLearner, MAPPOLearner
from covermarl.config_io import ConfigError

__all__ = ["DEFAULT_LEARNER", "LEARNERS", "algo_config_class", "learner_class"]

LEARNERS: dict[str, type] = {
    MADDPG.name: MADDPG,
    MAPPOLearner.name: MAPPOLearner,
    IPPOLearner.name: IPPOLearner,
}
"""`algo.name` -> learner class (each has `config_class` and `from_config`). `mappo` and
`ippo` are the one `PPOLearner` (`algos.ppo`), whose `algo.name` picks the value input."""

DEFAULT_LEARNER = "maddpg"
"""The learner of configs and checkpoints that name none (all written before the registry)."""


def learner_class(name: str) -> Any:
    """The learner class registered as `name`; unknown names raise `ConfigError`."""
    try:
        return LEARNERS[name]
    except (KeyError, TypeError):
        raise ConfigError(
            f"algo.name {name!r} is not a learner; known: {sorted(LEARNERS)}"
        ) from None


def algo_config_class(name: str) -> type:
    """The config dataclass of learner `name` (the `algo` section's schema)."""
    cls: type = learner_class(name).config_class
    return cls
