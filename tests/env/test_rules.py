"""Hand-made layouts with scripted actions: every reward term, move conflicts, battery,
dynamic obstacles, coverage and termination, checked against values derived by hand."""

from __future__ import annotations

import numpy as np
import pytest
from env_helpers import DOWN, LEFT, NOOP, RIGHT, UP, hand_core, play, terms

MOVE = -0.11  # -(lambda1 * 1 + lambda2 * 0)
IDLE = -0.15  # -lambda3


def overlap(v: int) -> float:
    """The paper's overlap penalty for entering a cell visited v >= 1 times."""
    return -min(0.5 * v**1.5, 5.0)


def test_cover_then_growing_overlap_up_to_the_cap() -> None:
    # one agent bounces between (0,0) and (0,1); (0,2) stays unvisited so the episode runs
    core = hand_core(["..."], [(0, 0)], autoreset=False)
    r = play(core, RIGHT)
    assert terms(r, 0) == pytest.approx({"cover": 10, "overlap": 0, "energy": MOVE, "collision": 0})
    assert r.reward[0, 0] == pytest.approx(10 + MOVE)
    # entering (0,0): V=1, (0,1): V=1, (0,0): V=2, (0,1): V=2, ... up to V=6 (capped at 5)
    for v in [1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6]:
        r = play(core, LEFT if core.world.agent_pos[0, 0, 1] == 1 else RIGHT)
        assert terms(r, 0) == pytest.approx(
            {"cover": 0, "overlap": overlap(v), "energy": MOVE, "collision": 0}, abs=1e-6
        )
        assert r.reward[0, 0] == pytest.approx(r.reward_terms[0, 0].sum(), abs=1e-6)
    assert overlap(5) == -5.0 and overlap(4) == -4.0  # the cap binds from V = 5 on
    assert core.world.visits[0, 0].tolist() == [7, 7, 0]


def test_noop_costs_lambda3_and_is_not_a_visit() -> None:
    core = hand_core(["..."], [(0, 1)])
    r = play(core, NOOP)
    assert terms(r, 0) == pytest.approx({"cover": 0, "overlap": 0, "energy": IDLE, "collision": 0})
    assert core.world.visits[0, 0].tolist() == [0, 1, 0]
    assert not r.moved[0, 0]


def test_move_into_a_stayer_fails_with_minus_10() -> None:
    core = hand_core(["..."], [(0, 0), (0, 1)])
    r = play(core, RIGHT, NOOP)
    assert terms(r, 0) == pytest.approx(
        {"cover": 0, "overlap": 0, "energy": MOVE, "collision": -10}
    )
    assert terms(r, 1) == pytest.approx({"cover": 0, "overlap": 0, "energy": IDLE, "collision": 0})
    assert core.world.agent_pos[0].tolist() == [[0, 0], [0, 1]]
    assert core.world.visits[0, 0].tolist() == [1, 1, 0]
    assert r.collided[0].tolist() == [True, False]


@pytest.mark.parametrize("order", [((0, 0), (0, 2)), ((0, 2), (0, 0))])
def test_contested_target_goes_to_the_lower_index(order: tuple) -> None:
    core = hand_core(["..."], list(order), autoreset=False)
    r = play(core, RIGHT if order[0] == (0, 0) else LEFT, LEFT if order[0] == (0, 0) else RIGHT)
    assert terms(r, 0) == pytest.approx({"cover": 10, "overlap": 0, "energy": MOVE, "collision": 0})
    assert terms(r, 1) == pytest.approx(
        {"cover": 0, "overlap": 0, "energy": MOVE, "collision": -10}
    )
    assert core.world.agent_pos[0].tolist() == [[0, 1], list(order[1])]


def test_swap_fails_for_both() -> None:
    core = hand_core([".."], [(0, 0), (0, 1)])
    r = play(core, RIGHT, LEFT)
    for i in (0, 1):
        assert terms(r, i) == pytest.approx(
            {"cover": 0, "overlap": 0, "energy": MOVE, "collision": -10}
        )
    assert core.world.agent_pos[0].tolist() == [[0, 0], [0, 1]]


def test_chain_move_is_allowed_and_covers_the_map() -> None:
    core = hand_core(["..."], [(0, 0), (0, 1)], autoreset=False)
    r = play(core, RIGHT, RIGHT)
    assert terms(r, 0) == pytest.approx(
        {"cover": 0, "overlap": overlap(1), "energy": MOVE, "collision": 0}
    )
    assert terms(r, 1) == pytest.approx({"cover": 10, "overlap": 0, "energy": MOVE, "collision": 0})
    assert core.world.agent_pos[0].tolist() == [[0, 1], [0, 2]]
    assert core.world.visits[0, 0].tolist() == [1, 2, 1]
    # every free cell is covered: the episode terminates, every agent with it
    assert r.terminated[0] and not r.truncated[0] and r.agent_terminated[0].all()
    assert r.coverage[0] == 1.0


def test_blocked_chain_fails_back_to_its_tail() -> None:
    # 2 stays, so 1's move fails, which in turn makes 0's target a stayer
    core = hand_core(["...."], [(0, 0), (0, 1), (0, 2)])
    r = play(core, RIGHT, RIGHT, NOOP)
    assert r.collided[0].tolist() == [True, True, False]
    assert r.reward_terms[0, :2, 3].tolist() == [-10, -10]
    assert core.world.agent_pos[0].tolist() == [[0, 0], [0, 1], [0, 2]]


def test_rotation_cycle_moves_everyone() -> None:
    # a 2x2 ring of 4 agents moving clockwise: no stayer, no swap, no shared target
    core = hand_core(["..", ".."], [(0, 0), (0, 1), (1, 1), (1, 0)], autoreset=False)
    r = play(core, RIGHT, DOWN, LEFT, UP)
    assert r.moved[0].all() and not r.collided[0].any()
    assert core.world.agent_pos[0].tolist() == [[0, 1], [1, 1], [1, 0], [0, 0]]


def test_dynamic_obstacle_target_fails_and_proximity_costs_one() -> None:
    # the obstacle at (0,1) is boxed in by agent 0 at (0,0) and agent 1 at (0,2): it stays
    core = hand_core(["..."], [(0, 0), (0, 2)], n_dynamic_obstacles=1, dynamic_starts=((0, 1),))
    r = play(core, RIGHT, NOOP)
    assert core.world.dyn_pos[0].tolist() == [[0, 1]]
    # a collision (-10) replaces the proximity penalty; agent 1 is next to it: -1
    assert terms(r, 0) == pytest.approx(
        {"cover": 0, "overlap": 0, "energy": MOVE, "collision": -10}
    )
    assert terms(r, 1) == pytest.approx({"cover": 0, "overlap": 0, "energy": IDLE, "collision": -1})
    assert r.near_obstacle[0].tolist() == [False, True]
    assert core.world.agent_pos[0].tolist() == [[0, 0], [0, 2]]


def test_proximity_counts_only_inside_the_window() -> None:
    # window 3 (half-width 1), d_margin 2: an obstacle two cells away in a line is outside
    # the window, one diagonal away (Manhattan 2) is inside. The obstacle at (0,2) is boxed
    # in by static cells and agent 2 below it.
    layout = [
        "##.##",
        "#...#",
        ".....",
    ]
    core = hand_core(
        layout,
        [(1, 1), (2, 2), (1, 2)],
        n_dynamic_obstacles=1,
        dynamic_starts=((0, 2),),
        window=3,
        d_margin=2,
    )
    r = play(core, NOOP, NOOP, NOOP)
    assert core.world.dyn_pos[0].tolist() == [[0, 2]]
    # agent 0: diff (1,1), inside, d=2; agent 1: diff (2,0), d=2 but outside; agent 2: d=1
    assert r.near_obstacle[0].tolist() == [True, False, True]
    r = play(core, DOWN, RIGHT, NOOP)  # agent 0 to (2,1): diff (2,1); agent 1 to (2,3)
    assert core.world.agent_pos[0].tolist() == [[2, 1], [2, 3], [1, 2]]
    assert r.near_obstacle[0].tolist() == [False, False, True]
    assert r.reward_terms[0, :, 3].tolist() == [0, 0, -1]
    core2 = hand_core(
        ["...", "...", "..."],
        [(1, 1), (0, 1), (1, 0), (1, 2)],
        n_dynamic_obstacles=1,
        dynamic_starts=((0, 0),),
        window=3,
        d_margin=2,
    )
    r = play(core2, NOOP, NOOP, NOOP, NOOP)
    # the obstacle is boxed in a corner by agents 1 and 2; agent 0 sees it diagonally (d=2)
    assert core2.world.dyn_pos[0].tolist() == [[0, 0]]
    assert r.near_obstacle[0].tolist() == [True, True, True, False]
    assert r.reward_terms[0, :, 3].tolist() == [-1, -1, -1, 0]


def test_battery_termination_and_the_agent_stays_as_an_obstacle() -> None:
    # capacity 0.22 = two moves of 0.11
    core = hand_core(["....", "...."], [(0, 0), (1, 3)], battery_capacity=0.22, autoreset=False)
    play(core, RIGHT, NOOP)
    assert core.world.battery[0].tolist() == pytest.approx([0.11, 0.22])
    r = play(core, RIGHT, NOOP)
    assert r.depleted[0].tolist() == [True, False]
    assert r.agent_terminated[0].tolist() == [True, False]
    assert not r.terminated[0]
    assert core.world.alive[0].tolist() == [False, True]
    assert core.last_obs.mask[0, 0].tolist() == [False, False, False, False, True]
    with pytest.raises(ValueError, match="masked action 3 for agent_0"):
        play(core, RIGHT, NOOP)
    # the dead agent at (0,2) blocks: agent 1 walks up to (0,3), then left into it
    play(core, NOOP, UP)
    r = play(core, NOOP, LEFT)
    assert r.collided[0].tolist() == [False, True]
    assert r.reward_terms[0, 0].tolist() == [0, 0, 0, 0]  # a dead agent earns nothing
    assert core.world.agent_pos[0].tolist() == [[0, 2], [0, 3]]
    # a failed move drains too: agent 1's battery is now empty, so the episode terminates
    assert r.depleted[0].tolist() == [False, True] and r.terminated[0]


def test_all_batteries_empty_terminates_the_episode() -> None:
    core = hand_core(["....."], [(0, 0)], battery_capacity=0.11, autoreset=False)
    r = play(core, RIGHT)
    assert r.terminated[0] and r.agent_terminated[0, 0]
    assert r.coverage[0] == pytest.approx(2 / 5)


def test_idle_drain_empties_a_waiting_agent() -> None:
    core = hand_core(["..."], [(0, 0)], battery_capacity=0.1, idle_drain=0.05)
    play(core, NOOP)
    assert core.world.battery[0, 0] == pytest.approx(0.05)
    r = play(core, NOOP)
    assert r.depleted[0, 0] and r.terminated[0]


def test_coverage_counts_cells_entered_and_truncation_at_max_steps() -> None:
    core = hand_core(["....", "#..."], [(0, 0)], max_steps=3, autoreset=False)
    expected = [2 / 7, 3 / 7, 3 / 7]
    for t, action in enumerate([RIGHT, DOWN, UP]):
        r = play(core, action)
        assert r.coverage[0] == pytest.approx(expected[t])
        assert r.truncated[0] == (t == 2) and not r.terminated[0]
    # a finished env without autoreset is frozen until reset
    r = play(core, NOOP)
    assert r.reward[0, 0] == 0 and core.world.t[0] == 3


def test_autoreset_returns_the_final_observation() -> None:
    core = hand_core([".."], [(0, 0)])
    r = play(core, RIGHT)
    assert r.terminated[0] and r.done_idx.tolist() == [0]
    assert r.final_obs.state_grid[0, 0].tolist() == [[0, 1]]  # agent 1-based at (0,1)
    assert r.obs.first[0] and r.obs.state_grid[0, 0].tolist() == [[1, 0]]  # new episode
    assert r.next_obs().state_grid[0, 0].tolist() == [[0, 1]]
    assert core.world.visits[0].tolist() == [[1, 0]]
    assert np.array_equal(r.obs.grid, core.last_obs.grid)
