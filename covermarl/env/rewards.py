"""Reward terms of paper section 5.1 as pure functions of arrays.

Each term maps what happened this step to an (E, k) float32 array; none reads or writes env
state. `V_prev` is V_tot of the entered cell read *before* this step's visits are added.
"""

from __future__ import annotations

import numpy as np

from covermarl.env.config import EnvConfig


def cover_reward(moved: np.ndarray, v_prev: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """R_cover = +reward_cover for a successful move into a cell with V_tot = 0.

    moved (E,k) bool, v_prev (E,k) int -> (E,k) float32.
    """
    return np.where(moved & (v_prev == 0), cfg.reward_cover, 0.0).astype(np.float32)


def overlap_reward(moved: np.ndarray, v_prev: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """R_overlap = -min(0.5 V_tot^1.5, 5) for a successful move into a covered cell."""
    v = v_prev.astype(np.float64)
    pen = np.minimum(cfg.overlap_scale * v**cfg.overlap_power, cfg.overlap_cap)
    return np.where(moved & (v_prev >= 1), -pen, 0.0).astype(np.float32)


def energy_reward(attempted: np.ndarray, active: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """R_energy = -(lambda1 d + lambda2 theta) for a move attempt (d = 1, theta = 0), else
    -lambda3 for NoOp; 0 for agents no longer active (battery empty before the step)."""
    move_cost = cfg.lambda1 * 1.0 + cfg.lambda2 * 0.0
    r = np.where(attempted, -move_cost, -cfg.lambda3)
    return np.where(active, r, 0.0).astype(np.float32)


def collision_reward(collided: np.ndarray, near: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """R_collision = -10 if the move failed on an occupied target, else -1 if a dynamic
    obstacle in the window is within d_margin (Manhattan) after the move, else 0."""
    r = np.where(collided, -cfg.collision_penalty, np.where(near, -cfg.proximity_penalty, 0.0))
    return r.astype(np.float32)
