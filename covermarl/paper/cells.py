"""Table 1's cells (grid and observation window) and what "the same maps" means for them."""

from __future__ import annotations

from typing import Any

from covermarl.config_io import to_dict
from covermarl.env.config import EnvConfig

SETTINGS: tuple[str, ...] = ("10x10_w3", "10x10_w9", "20x20_w5", "20x20_w17")
"""Table 1's columns: grid and observation window."""


def setting_of(env: EnvConfig) -> str:
    """`<H>x<W>_w<window>`, the setting key of an environment."""
    return f"{env.height}x{env.width}_w{env.window}"


def map_fields(env: EnvConfig) -> dict[str, Any]:
    """The env fields that decide the maps and the episode (not what agents observe)."""
    d: dict[str, Any] = to_dict(env)
    for key in ("observation", "window"):
        d.pop(key)
    return d


OBSERVATION_FIELDS: tuple[str, ...] = ("observation", "window", "comm_range", "coverage_map")
"""Env fields that change only what agents observe."""

REWARD_FIELDS: tuple[str, ...] = (
    "reward_cover",
    "overlap_scale",
    "overlap_power",
    "overlap_cap",
    "lambda2",
    "lambda3",
    "collision_penalty",
    "proximity_penalty",
    "d_margin",
    "extra_rewards",
    "extra_reward_coefs",
)
"""Env fields that change only the reward (`lambda1` also drains the battery, so it stays
out of this list)."""


def episode_fields(env: EnvConfig) -> dict[str, Any]:
    """The env fields that decide the held-out episodes a policy is measured on (maps, team,
    obstacles, horizon, battery): everything but `OBSERVATION_FIELDS` and `REWARD_FIELDS`,
    which are part of a method (what it observes, what it is trained on)."""
    d: dict[str, Any] = to_dict(env)
    for key in (*OBSERVATION_FIELDS, *REWARD_FIELDS):
        d.pop(key)
    return d


def episode_differences(a: EnvConfig, b: EnvConfig) -> list[str]:
    """The `episode_fields` where `a` and `b` differ (empty: the same held-out episodes)."""
    fa, fb = episode_fields(a), episode_fields(b)
    return sorted(k for k in fa if fa[k] != fb.get(k))
