"""Reward terms of paper section 5.1 as pure functions of arrays.

Each term maps what happened this step to an (E, k) float32 array; none reads or writes env
state. `V_prev` is V_tot of the entered cell read *before* this step's visits are added.
`outcome_table` evaluates all four on every possible outcome of an agent's step; the core
reads its rewards from that table. Terms beyond the paper's four (`EXTRA_REWARDS`) are pure
functions of a `StepContext`, switched on by `EnvConfig.extra_rewards`; adding one is one
function and one registry entry (see the end of this module).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import get_args

import numpy as np

from covermarl.env.config import EnvConfig, ExtraReward
from covermarl.env.types import REWARD_TERMS


def cover_reward(moved: np.ndarray, v_prev: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """R_cover = +reward_cover for a successful move into a cell with V_tot = 0.

    moved (E,k) bool, v_prev (E,k) int -> (E,k) float32.
    """
    gain = np.float32(cfg.reward_cover)
    return np.where(moved & (v_prev == 0), gain, np.float32(0.0))


def overlap_penalty(v: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """-min(overlap_scale V^overlap_power, overlap_cap) as float32 for visit counts v >= 1."""
    v = np.asarray(v, dtype=np.float64)
    return (-np.minimum(cfg.overlap_scale * v**cfg.overlap_power, cfg.overlap_cap)).astype(
        np.float32
    )


def overlap_reward(moved: np.ndarray, v_prev: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """R_overlap = -min(0.5 V_tot^1.5, 5) for a successful move into a covered cell."""
    pen = overlap_penalty(v_prev, cfg)
    return np.where(moved & (v_prev >= 1), pen, np.float32(0.0))


def energy_reward(attempted: np.ndarray, active: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """R_energy = -(lambda1 d + lambda2 theta) for a move attempt (d = 1, theta = 0), else
    -lambda3 for NoOp; 0 for agents no longer active (battery empty before the step)."""
    move_cost = np.float32(-(cfg.lambda1 * 1.0 + cfg.lambda2 * 0.0))
    idle = np.where(active, np.float32(-cfg.lambda3), np.float32(0.0))
    return np.where(attempted, move_cost, idle)  # attempted implies active


def collision_reward(collided: np.ndarray, near: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """R_collision = -10 if the move failed on an occupied target, else -1 if a dynamic
    obstacle in the window is within d_margin (Manhattan) after the move, else 0."""
    close = np.where(near, np.float32(-cfg.proximity_penalty), np.float32(0.0))
    return np.where(collided, np.float32(-cfg.collision_penalty), close)


# --- all terms as one table over step outcomes ----------------------------------------------
# A step's outcome for one agent is three small numbers; `outcome_code` packs them into one
# row index of `outcome_table`, so the core gets the four terms and their sum with two table
# lookups instead of about fifteen array passes. The table is these pure functions evaluated
# on every outcome, so the two cannot disagree.
#   visit: 0 = did not move, v + 1 = moved into a cell with V_tot = v before the step
#   energy: 0 = inactive (battery already empty), 1 = NoOp, 2 = move attempt
#   contact: 0 = nothing, 1 = dynamic obstacle near (no collision), 2 = collided
ENERGY_STATES = 3
CONTACT_STATES = 3
_ROW = ENERGY_STATES * CONTACT_STATES


def outcome_code(visit: np.ndarray, energy: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """Row of `outcome_table` per agent: visit, energy, contact (E,k) ints -> (E,k) int."""
    code = visit * _ROW
    code += energy * CONTACT_STATES
    code += contact
    return code


def outcome_table(max_visits: int, cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """Every term on every outcome with V_tot <= max_visits -> terms (N,4) float32 in
    `REWARD_TERMS` order and their sum (N,) float32, added left to right (as the core always
    has: cover + overlap, + energy, + collision)."""
    visit, energy, contact = (
        a.reshape(-1)
        for a in np.meshgrid(
            np.arange(max_visits + 2),
            np.arange(ENERGY_STATES),
            np.arange(CONTACT_STATES),
            indexing="ij",
        )
    )
    assert np.array_equal(outcome_code(visit, energy, contact), np.arange(visit.size))
    moved, v_prev = visit > 0, np.maximum(visit - 1, 0)
    attempted, active = energy == 2, energy >= 1
    collided, near = contact == 2, contact == 1
    terms = np.stack(
        [
            cover_reward(moved, v_prev, cfg),
            overlap_reward(moved, v_prev, cfg),
            energy_reward(attempted, active, cfg),
            collision_reward(collided, near, cfg),
        ],
        axis=-1,
    )
    total = terms[:, 0] + terms[:, 1]
    total += terms[:, 2]
    total += terms[:, 3]
    return terms, total


# --- extra reward terms ----------------------------------------------------------------------
# A term beyond the paper's four is one pure function of a `StepContext`, registered in
# `EXTRA_REWARDS` and switched on by `EnvConfig.extra_rewards` (with a coefficient each in
# `EnvConfig.extra_reward_coefs`). The core computes the switched-on terms after the table
# lookup and appends them to `StepResult.reward_terms` in that order (`reward_term_names`);
# without any, the step runs exactly as before.


@dataclass(frozen=True)
class StepContext:
    """What an extra reward term may read about one step of E envs (k agents, m obstacles,
    H x W grids), after the moves and the visit update, before any auto-reset. The arrays are
    the core's own: a term reads them and never writes them.

    active (E,k) bool: the agent acted this step (battery not empty before it, env running);
    attempted (E,k) bool: it tried a move; moved (E,k) bool: the move succeeded;
    collided (E,k) bool: the move failed on an occupied target; near (E,k) bool: a dynamic
    obstacle within d_margin after the step (and no collision);
    visit (E,k) int32: V_tot of the entered cell after this step's visits, 0 where the agent
    did not move (so V_tot before the step = visit - 1; visit == 1 = a newly covered cell);
    agent_pos (E,k,2), dyn_pos (E,m,2) int64 (row, col) after the step;
    visits (E,H,W) int32 V_tot after the step; static (E,H,W) bool;
    covered_before, covered, free_cells (E,) int64: covered cells before and after the step.
    """

    config: EnvConfig
    active: np.ndarray
    attempted: np.ndarray
    moved: np.ndarray
    collided: np.ndarray
    near: np.ndarray
    visit: np.ndarray
    agent_pos: np.ndarray
    dyn_pos: np.ndarray
    visits: np.ndarray
    static: np.ndarray
    covered_before: np.ndarray
    covered: np.ndarray
    free_cells: np.ndarray


ExtraTerm = Callable[[StepContext], np.ndarray]
"""An extra reward term: `StepContext` -> (E,k) float32, before its coefficient."""


def team_cover_reward(ctx: StepContext) -> np.ndarray:
    """R_team_cover = the number of cells the whole team newly covered this step, given to
    every active agent: shared credit for the team's progress (an agent's own `cover` term
    ignores its teammates' new cells, so alone it rewards racing, not splitting the grid).
    0 for agents that did not act. (E,k) float32."""
    gained = (ctx.covered - ctx.covered_before).astype(np.float32)  # (E,)
    return np.where(ctx.active, gained[:, None], np.float32(0.0))


def step_cost_reward(ctx: StepContext) -> np.ndarray:
    """R_step_cost = -1 for every active agent, every step the episode runs: the team's
    makespan as a cost. The paper's energy term charges a NoOp less than a move over covered
    cells plus its overlap penalty, so an agent far from the last uncovered cells does best
    by parking; this term pays for the wait instead and only ends when the episode does
    (every free cell covered, or the time limit). 0 for agents that did not act.
    (E,k) float32."""
    return np.where(ctx.active, np.float32(-1.0), np.float32(0.0))


EXTRA_REWARDS: dict[str, ExtraTerm] = {
    "team_cover": team_cover_reward,
    "step_cost": step_cost_reward,
}
"""Name -> extra reward term (`EnvConfig.extra_rewards` picks from these)."""
if set(EXTRA_REWARDS) != set(get_args(ExtraReward)):  # the config's choices are these names
    raise ImportError(
        f"EXTRA_REWARDS {sorted(EXTRA_REWARDS)} and env.config.ExtraReward "
        f"{sorted(get_args(ExtraReward))} disagree"
    )


def reward_term_names(cfg: EnvConfig) -> tuple[str, ...]:
    """Names of the last axis of `StepResult.reward_terms` for this config: the paper's four
    (`REWARD_TERMS`) then the switched-on extra terms."""
    return (*REWARD_TERMS, *cfg.extra_rewards)


def extra_rewards(ctx: StepContext) -> np.ndarray:
    """Every switched-on extra term times its coefficient: (E,k,n) float32 in
    `cfg.extra_rewards` order."""
    cfg = ctx.config
    out = np.empty((*ctx.moved.shape, len(cfg.extra_rewards)), dtype=np.float32)
    for j, (name, coef) in enumerate(zip(cfg.extra_rewards, cfg.extra_reward_coefs, strict=True)):
        out[..., j] = EXTRA_REWARDS[name](ctx) * np.float32(coef)
    return out
