"""Helpers for the environment tests: tiny hand-made worlds and independent recomputations."""

from __future__ import annotations

from typing import Any

import numpy as np

from covermarl.env import CoverageCore, EnvConfig, StepResult
from covermarl.env.types import ACTION_DELTAS

UP, DOWN, LEFT, RIGHT, NOOP = 0, 1, 2, 3, 4


def hand_core(
    layout: list[str], starts: list[tuple[int, int]], autoreset: bool = True, **fields: Any
) -> CoverageCore:
    """A single env on a fixed layout with fixed agent starts, reset with seed 0."""
    fields.setdefault("max_steps", 50)
    cfg = EnvConfig(
        layout=tuple(layout), n_agents=len(starts), agent_starts=tuple(starts), **fields
    )
    core = CoverageCore(cfg, num_envs=1, autoreset=autoreset)
    core.reset(0)
    return core


def play(core: CoverageCore, *actions: int) -> StepResult:
    """One step of a single env with one action per agent."""
    return core.step(np.array([actions], dtype=np.int64))


def terms(result: StepResult, agent: int) -> dict[str, float]:
    """Reward terms of `agent` in env 0 as a dict."""
    t = result.reward_terms[0, agent]
    return {"cover": t[0], "overlap": t[1], "energy": t[2], "collision": t[3]}


def naive_window(core: CoverageCore, env: int, agent: int) -> np.ndarray:
    """(3, z, z) ETR window of one agent rebuilt cell by cell from the world arrays."""
    w, z = core.world, core.window
    h, wd = core.height, core.width
    r0, c0 = w.agent_pos[env, agent]
    out = np.zeros((3, z, z), dtype=np.uint8)
    agents = {tuple(p) for p in w.agent_pos[env]}
    dyn = {tuple(p) for p in w.dyn_pos[env]}
    for i in range(z):
        for j in range(z):
            r, c = r0 - z // 2 + i, c0 - z // 2 + j
            if not (0 <= r < h and 0 <= c < wd):
                out[1, i, j] = 1
                continue
            out[1, i, j] = w.static[env, r, c]
            out[2, i, j] = min(int(w.visits[env, r, c]), 255)
            if (r, c) in agents:
                out[0, i, j] = 1
            elif (r, c) in dyn:
                out[0, i, j] = 2
    return out


def naive_mask(core: CoverageCore, env: int, agent: int) -> np.ndarray:
    """(5,) bool action mask recomputed from the world arrays."""
    w = core.world
    mask = np.zeros(5, dtype=bool)
    mask[NOOP] = True
    if not w.alive[env, agent]:
        return mask
    r, c = w.agent_pos[env, agent]
    for a in range(4):
        rr, cc = r + ACTION_DELTAS[a][0], c + ACTION_DELTAS[a][1]
        inside = 0 <= rr < core.height and 0 <= cc < core.width
        mask[a] = inside and not w.static[env, rr, cc]
    return mask


def naive_state_grid(core: CoverageCore, env: int) -> np.ndarray:
    """(5, H, W) global state grid recomputed from the world arrays."""
    w = core.world
    s = np.zeros((5, core.height, core.width), dtype=np.uint8)
    for i, (r, c) in enumerate(w.agent_pos[env]):
        s[0, r, c] = i + 1
    for r, c in w.dyn_pos[env]:
        s[1, r, c] = 1
    s[2] = w.static[env]
    s[3] = np.minimum(w.visits[env], 255)
    s[4] = w.visits[env] > 0
    return s
