"""Turn a `--policy` spec (planner name or checkpoint path) into a `Policy`.

Planner names go to `covermarl.planners.make_planner`; anything else must be an existing
checkpoint file or run folder, loaded by `covermarl.training.checkpoint.load_policy`. Both
are imported lazily, so evaluating a planner never loads torch.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from covermarl.env.config import EnvConfig
from covermarl.errors import CovermarlError
from covermarl.policy import Policy


class PolicySpecError(CovermarlError, ValueError):
    """A policy spec is neither a known planner nor an existing checkpoint path."""

    exit_status = 2


class IncompatiblePolicyError(PolicySpecError):
    """A checkpoint was trained for an environment its actors cannot act in."""


# fields a decentralized actor's input shape and output depend on
COMPATIBILITY_FIELDS = ("n_agents", "observation", "window")
"""EnvConfig fields a checkpoint and the evaluation env must share."""


def planner_names() -> tuple[str, ...]:
    """The planner names of `covermarl.planners.PLANNERS`."""
    from covermarl.planners import PLANNERS

    return tuple(PLANNERS)


def check_compatible(trained: EnvConfig, target: EnvConfig, where: str = "checkpoint") -> None:
    """Raise `IncompatiblePolicyError` if `trained` and `target` differ in a field of
    `COMPATIBILITY_FIELDS` (map size, obstacles and horizon may differ)."""
    diffs = [
        f"{f}: trained {getattr(trained, f)!r}, evaluation {getattr(target, f)!r}"
        for f in COMPATIBILITY_FIELDS
        if getattr(trained, f) != getattr(target, f)
    ]
    if diffs:
        raise IncompatiblePolicyError(
            f"{where} does not fit the evaluation environment ({'; '.join(diffs)})"
        )


def resolve_policy(
    spec: str, env_config: EnvConfig, seed: int = 0, device: str = "cpu", sample: bool = False
) -> Policy:
    """A planner by name (seeded with `seed`) or a checkpoint path as a policy: greedy
    (masked argmax) by default, sampling its masked softmax with `sample=True`.

    Raises `PolicySpecError` when `spec` is neither a planner nor an existing path or the
    checkpoint cannot be loaded, and `IncompatiblePolicyError` when the checkpoint's env
    config differs from `env_config` in `COMPATIBILITY_FIELDS`.
    """
    names = planner_names()
    if spec in names:
        planners = importlib.import_module("covermarl.planners")
        policy: Policy = planners.make_planner(spec, env_config, seed)
        return policy
    path = Path(spec)
    if not path.exists():
        raise PolicySpecError(
            f"policy {spec!r} is neither a planner {list(names)} nor an existing checkpoint "
            f"file or run folder"
        )
    # imported here: the checkpoint module loads torch
    checkpoint = importlib.import_module("covermarl.training.checkpoint")
    try:
        policy, trained = checkpoint.load_policy(path, device=device, greedy=not sample)
    except checkpoint.CheckpointError as err:
        raise PolicySpecError(f"cannot load checkpoint {spec}: {err}") from err
    check_compatible(trained, env_config, where=f"checkpoint {spec}")
    return policy
