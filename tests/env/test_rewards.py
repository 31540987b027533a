"""The reward table the core reads (`rewards.outcome_table`) against the pure term functions."""

from __future__ import annotations

import numpy as np
import pytest

from covermarl.env import rewards as R
from covermarl.env.config import EnvConfig


@pytest.mark.parametrize(
    "fields",
    [
        {},
        {"lambda1": 0.3, "lambda3": 0.05, "reward_cover": 4.0, "overlap_cap": 2.5},
        {"overlap_scale": 1.0, "overlap_power": 2.0, "proximity_penalty": 0.5},
    ],
)
def test_table_rows_equal_the_term_functions_on_random_outcomes(fields: dict) -> None:
    cfg = EnvConfig(height=6, width=6, n_agents=2, n_static_obstacles=2, max_steps=30, **fields)
    max_visits = cfg.max_steps + 1
    table, total = R.outcome_table(max_visits, cfg)
    rng = np.random.default_rng(0)
    shape = (64, 5)
    # consistent outcomes: a mover attempted and did not collide; collided => attempted
    energy = rng.integers(0, R.ENERGY_STATES, shape)
    attempted, active = energy == 2, energy >= 1
    collided = attempted & (rng.random(shape) < 0.3)
    moved = attempted & ~collided & (rng.random(shape) < 0.8)
    near = active & ~collided & (rng.random(shape) < 0.3)
    v_prev = np.where(moved, rng.integers(0, max_visits + 1, shape), 0)
    visit = np.where(moved, v_prev + 1, 0)
    contact = 2 * collided + near
    code = R.outcome_code(visit, energy, contact)
    expected = np.stack(
        [
            R.cover_reward(moved, v_prev, cfg),
            R.overlap_reward(moved, v_prev, cfg),
            R.energy_reward(attempted, active, cfg),
            R.collision_reward(collided, near, cfg),
        ],
        axis=-1,
    )
    assert table.dtype == total.dtype == np.float32
    np.testing.assert_array_equal(table[code], expected)
    # the total is the float32 sum of the terms in REWARD_TERMS order
    summed = ((expected[..., 0] + expected[..., 1]) + expected[..., 2]) + expected[..., 3]
    np.testing.assert_array_equal(total[code], summed)
    assert np.isfinite(table).all()


def test_codes_cover_the_table_exactly() -> None:
    cfg = EnvConfig(height=5, width=5, n_agents=1, n_static_obstacles=0, max_steps=7)
    table, total = R.outcome_table(8, cfg)
    assert len(table) == len(total) == (8 + 2) * R.ENERGY_STATES * R.CONTACT_STATES
    last = R.outcome_code(np.array(9), np.array(2), np.array(2))
    assert int(last) == len(table) - 1
    # a move into a fresh cell: cover, the move's energy, no collision
    row = table[int(R.outcome_code(np.array(1), np.array(2), np.array(0)))]
    np.testing.assert_allclose(row, [cfg.reward_cover, 0.0, -cfg.lambda1, 0.0], rtol=1e-6)
