"""The shared grid helpers: BFS distances, target matching, safe moves."""

import numpy as np

from covermarl.env import NOOP, CoverageCore, EnvConfig
from covermarl.planners._grid import (
    UNREACHABLE,
    all_pairs_distances,
    assign_targets,
    bfs_path,
    distances_from,
    neighbour_table,
    plan_moves,
)


def test_distances_around_a_wall() -> None:
    # 3x3 with the middle column blocked except the bottom: (0,0) -> (0,2) goes round
    passable = np.ones((3, 3), dtype=bool)
    passable[0:2, 1] = False
    d = distances_from(passable, [0])[0]
    assert d[2] == 6 and d[8] == 4 and d[1] == UNREACHABLE
    allp = all_pairs_distances(passable)
    assert allp[0, 2] == allp[2, 0] == 6 and allp[1, 1] == UNREACHABLE
    assert bfs_path(passable.ravel(), 0, 2, 3) == [0, 3, 6, 7, 8, 5, 2]


def test_assignment_never_shares_a_target_while_another_is_left() -> None:
    # both agents are nearest to target 0; the cheaper pair wins it, the other takes target 1
    cost = np.array([[1.0, 5.0], [2.0, 3.0]])
    assert assign_targets(cost).tolist() == [0, 1]
    # one target for two agents: the nearer gets it, the other none (unless sharing)
    one = np.array([[4.0], [2.0]])
    assert assign_targets(one).tolist() == [-1, 0]
    assert assign_targets(one, share_when_short=True).tolist() == [0, 0]
    assert assign_targets(np.array([[np.inf]])).tolist() == [-1]


def test_contested_cell_goes_to_the_lower_index_agent() -> None:
    # agents at (0,0) and (0,2) both want (0,1): agent 0 moves, agent 1 waits (the core would
    # bounce agent 1 with a -10 collision otherwise)
    cfg = EnvConfig(layout=("...",), n_agents=2, agent_starts=((0, 0), (0, 2)))
    core = CoverageCore(cfg, 1)
    obs = core.reset(0)
    passable = np.ones((1, 3), dtype=bool)
    acts = plan_moves(
        all_pairs_distances(passable), neighbour_table(1, 3), passable, np.array([0, 2]),
        np.array([1, 1]), obs.mask[0], np.zeros(3, bool), np.zeros(3, np.int32),
        np.zeros(2, np.int64), np.random.default_rng(0),
    )  # fmt: skip
    assert acts.tolist() == [3, NOOP]
    res = core.step(acts[None])
    assert not res.collided.any() and res.moved[0].tolist() == [True, False]


def test_follower_enters_a_cell_its_leader_surely_leaves() -> None:
    # a line: agent 0 at (0,1) heads right, agent 1 at (0,0) follows into (0,1) this step
    cfg = EnvConfig(layout=("....",), n_agents=2, agent_starts=((0, 1), (0, 0)))
    core = CoverageCore(cfg, 1)
    obs = core.reset(0)
    passable = np.ones((1, 4), dtype=bool)
    acts = plan_moves(
        all_pairs_distances(passable), neighbour_table(1, 4), passable, np.array([1, 0]),
        np.array([3, 2]), obs.mask[0], np.zeros(4, bool), np.zeros(4, np.int32),
        np.zeros(2, np.int64), np.random.default_rng(0),
    )  # fmt: skip
    assert acts.tolist() == [3, 3]
    res = core.step(acts[None])
    assert res.moved.all() and not res.collided.any()
