"""Robustness of the classical planners: agents back off from dynamic obstacles in dead ends,
and DARP agents whose path is done help with the cells left elsewhere."""

import numpy as np
import torch

from covermarl.env import NOOP, CoverageCore, EnvConfig
from covermarl.planners import DarpPlanner, GreedyPlanner
from covermarl.planners._grid import (
    _BACKOFF_AFTER,
    _BACKOFF_HOLD,
    all_pairs_distances,
    neighbour_table,
    plan_moves,
)

torch.set_num_threads(1)

# a pocket (1,2)-(2,2) whose only exit is (0,2), below a free top row
POCKET = ("....", "##.#", "##.#")
W = 4


def _cell(r: int, c: int) -> int:
    return r * W + c


def _plan(stuck: int, hold: np.ndarray, dyn_cell: int, agent: int) -> tuple[int, np.ndarray]:
    """Action of one agent at `agent` heading for the pocket's end (2,2) with a dynamic
    obstacle at `dyn_cell`; `hold` (1,) is updated in place."""
    cfg = EnvConfig(layout=POCKET, n_agents=1, agent_starts=(divmod(agent, W),))
    obs = CoverageCore(cfg, 1).reset(0)
    passable = np.array([[ch == "." for ch in row] for row in POCKET])
    dyn = np.zeros(passable.size, dtype=bool)
    dyn[dyn_cell] = True
    acts = plan_moves(
        all_pairs_distances(passable), neighbour_table(*passable.shape), passable,
        np.array([agent]), np.array([_cell(2, 2)]), obs.mask[0], dyn,
        np.zeros(passable.size, np.int32), np.array([stuck], dtype=np.int64),
        np.random.default_rng(0), hold,
    )  # fmt: skip
    return int(acts[0]), hold


def test_agent_waits_then_backs_off_from_an_obstacle_in_a_pocket() -> None:
    hold = np.zeros(1, dtype=np.int64)
    # first it waits: the obstacle may leave by itself
    act, _ = _plan(0, hold, _cell(1, 2), _cell(0, 2))
    assert act == NOOP and hold[0] == 0
    # after waiting, it clears the pocket's exit: Left to (0,1) or Right to (0,3)
    act, _ = _plan(_BACKOFF_AFTER, hold, _cell(1, 2), _cell(0, 2))
    assert act in (2, 3) and hold[0] == _BACKOFF_HOLD
    # it keeps clear (stays) while the obstacle still blocks the only way to the target
    act, _ = _plan(0, hold, _cell(1, 2), _cell(0, 1))
    assert act == NOOP and hold[0] == _BACKOFF_HOLD - 1
    # the obstacle came out to the exit next to it: it retreats further, to (0,0)
    act, _ = _plan(0, hold, _cell(0, 2), _cell(0, 1))
    assert act == 2
    # the obstacle left the way (it is at the top right now): the agent goes on at once
    act, _ = _plan(0, hold, _cell(0, 3), _cell(0, 1))
    assert act == 3 and hold[0] == 0


def test_greedy_covers_a_deep_pocket_held_by_a_dynamic_obstacle() -> None:
    # a 3-cell pocket (1..3,4) below a free top row; the obstacle starts inside, the agent
    # outside: the pocket's end is covered only once the obstacle has walked out past the
    # agent, which an agent waiting at the exit prevents
    cfg = EnvConfig(
        layout=("......", "####.#", "####.#", "####.#"), n_agents=1, agent_starts=((0, 0),),
        n_dynamic_obstacles=1, dynamic_starts=((1, 4),), max_steps=300,
    )  # fmt: skip
    seeds = list(range(16))
    core = CoverageCore(cfg, len(seeds), autoreset=False)
    obs = core.reset(seeds)
    planner = GreedyPlanner(cfg, seed=0)
    for _ in range(cfg.max_steps):
        if core.world.done.all():
            break
        obs = core.step(planner.act(obs, core.world)).obs
    assert (core.world.covered == core.world.free_cells).all()


def test_darp_agent_with_a_finished_path_helps_elsewhere() -> None:
    # two agents on an open 5x6 map (odd: DARP divides the fine grid); agent 1's path is cut
    # to its start cell, so agent 0, once its own path is done, comes to help
    cfg = EnvConfig(
        layout=("......",) * 5, n_agents=2, agent_starts=((0, 0), (4, 5)), max_steps=100
    )
    core = CoverageCore(cfg, 1, autoreset=False)
    obs = core.reset(0)
    planner = DarpPlanner(cfg, seed=0)
    actions = planner.act(obs, core.world)  # plans the episode
    region_1 = planner.regions(0) == 1
    assert region_1.sum() > 1
    planner._flat[0][1] = planner._flat[0][1][:1]  # agent 1 is done at once
    seen_0 = np.zeros_like(region_1)
    for _ in range(cfg.max_steps):
        r, c = core.world.agent_pos[0, 0]
        seen_0[r, c] = True
        if core.world.done.all():
            break
        obs = core.step(actions).obs
        actions = planner.act(obs, core.world)
    assert core.world.covered[0] == core.world.free_cells[0]
    assert (seen_0 & region_1).any()  # agent 0 went into agent 1's region
