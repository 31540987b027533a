"""Greedy, frontier and DARP reach 100% coverage on small connected static maps, never make
agents collide with each other, and respect the makespan lower bound."""

import numpy as np
import pytest
from planner_helpers import lower_bound, rollout

from covermarl.env import CoverageCore, EnvConfig
from covermarl.planners import make_planner, makespan_lower_bound

SEEDS = [11, 23, 35, 47, 59, 71]
CONFIGS = [
    EnvConfig(height=6, width=6, n_static_obstacles=5, n_agents=2, max_steps=200, window=3),
    EnvConfig(height=7, width=9, n_static_obstacles=10, n_agents=3, max_steps=200, window=3),
    EnvConfig(height=8, width=8, n_static_obstacles=12, n_agents=4, max_steps=200, window=5),
    # corridors and dead ends: a comb
    EnvConfig(
        layout=("#.#.#.#..", ".........", "#.##.##.#", "#.##.##.#", "........."),
        n_agents=2,
        max_steps=200,
        window=3,
    ),
]


def _free_cells(cfg: EnvConfig, seeds: list[int]) -> np.ndarray:
    core = CoverageCore(cfg, len(seeds))
    core.reset(seeds)
    return core.world.free_cells.copy()


@pytest.mark.parametrize("name", ["greedy", "frontier", "darp"])
@pytest.mark.parametrize("cfg", CONFIGS, ids=["6x6k2", "7x9k3", "8x8k4", "comb"])
def test_full_coverage_within_generous_horizon(name: str, cfg: EnvConfig) -> None:
    lb = lower_bound(_free_cells(cfg, SEEDS), cfg.n_agents)
    out = rollout(make_planner(name, cfg), cfg, SEEDS, steps=int(4 * lb.max() + 20))
    assert (out.steps_to_full > 0).all(), f"{name}: coverage {out.coverage}"
    assert (out.steps_to_full <= 4 * lb + 20).all()
    assert (out.steps_to_full >= lb).all()  # nobody beats the bound
    # no dynamic obstacles: every failed move would be an agent-agent conflict
    assert out.collisions == 0
    assert out.masked_actions == 0


def test_random_is_far_from_full_coverage_quickly() -> None:
    # the yardstick works: random walkers are slower than the lower bound by a wide margin
    cfg = CONFIGS[2]
    lb = lower_bound(_free_cells(cfg, SEEDS), cfg.n_agents)
    out = rollout(make_planner("random", cfg), cfg, SEEDS, steps=int(lb.max()))
    assert (out.steps_to_full < 0).all()


def test_makespan_lower_bound_by_hand() -> None:
    assert makespan_lower_bound(85, 3) == 28  # ceil(82 / 3)
    assert makespan_lower_bound(360, 5) == 71  # ceil(355 / 5)
    assert makespan_lower_bound(3, 3) == 0
    with pytest.raises(ValueError, match="n_agents"):
        makespan_lower_bound(10, 0)


def test_dynamic_obstacles_mostly_covered() -> None:
    # with random-walking obstacles 100% is not guaranteed, but a planner that steps around
    # them still covers nearly everything within 4x the bound + 20
    cfg = CONFIGS[2].replace(n_dynamic_obstacles=2)
    lb = lower_bound(_free_cells(cfg, SEEDS), cfg.n_agents)
    for name in ("greedy", "frontier", "darp"):
        out = rollout(make_planner(name, cfg), cfg, SEEDS, steps=int(4 * lb.max() + 20))
        assert out.coverage.mean() > 0.97, (name, out.coverage)
        assert out.masked_actions == 0
