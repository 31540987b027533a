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


def map_differences(a: EnvConfig, b: EnvConfig) -> list[str]:
    """The map-deciding fields where `a` and `b` differ (empty: they play the same maps)."""
    fa, fb = map_fields(a), map_fields(b)
    return sorted(k for k in fa if fa[k] != fb.get(k))
