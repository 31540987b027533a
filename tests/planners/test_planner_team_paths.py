"""The joint path search of DARP (`covermarl.planners.team_paths`): every move changes the
costs as predicted and keeps a partition with fixed starts; improved paths stay valid, are
never longer and are deterministic; DARP covers room and corridor maps within stated
factors of the makespan lower bound."""

import itertools

import numpy as np
import pytest
from planner_helpers import lower_bound, rollout
from scipy import ndimage

from covermarl.env import CoverageCore, EnvConfig
from covermarl.env.maps import grid_to_layout
from covermarl.planners import DarpPlanner, darp_plan, make_planner
from covermarl.planners import team_paths as tp
from covermarl.planners.darp import hand_over_tails
from covermarl.planners.maps import room_layout


def _connected_free(rng: np.random.Generator) -> np.ndarray:
    free = rng.random((int(rng.integers(2, 9)), int(rng.integers(2, 9)))) > 0.2
    labels, count = ndimage.label(free)
    if count == 0:
        free[0, 0] = True
        return free
    return labels == (np.argmax(np.bincount(labels.ravel())[1:]) + 1)


def _random_orders(rng: np.random.Generator, min_k: int) -> tuple[np.ndarray, int, int, tp._Orders]:
    """Distances d, cell count n, order count k (min_k..4, at most n) and k random orders
    partitioning the free cells of a random connected map."""
    free = _connected_free(rng)
    _, d = tp.free_cell_distances(free)
    n = len(d)
    k = int(rng.integers(min_k, min(4, n) + 1)) if n >= min_k else 1
    cuts = np.sort(rng.choice(np.arange(1, n), k - 1, replace=False)) if k > 1 else []
    return d, n, k, tp._Orders(np.split(rng.permutation(n), cuts), d)


def test_every_move_changes_the_costs_as_predicted() -> None:
    rng = np.random.default_rng(0)
    moves = 0
    for _ in range(60):
        d, n, k, st = _random_orders(rng, min_k=1)
        nb = tp.neighbour_lists(d, int(rng.integers(1, 3)))
        starts = [int(o[0]) for o in st.orders]
        for it in range(200):
            before = int((st.cost**2).sum())
            gain, move = tp._best_move(st, nb, 4, it % k)
            if move is None:
                continue
            tp._apply(st, move)
            moves += 1
            cost = np.array([int(d[o[:-1], o[1:]].sum()) for o in st.orders])
            assert np.array_equal(cost, st.cost), move  # the tables follow the orders
            assert int((cost**2).sum()) - before == gain < 0, move
            assert sorted(np.concatenate(st.orders).tolist()) == list(range(n))
            assert [int(o[0]) for o in st.orders] == starts
    assert moves > 500  # the check saw every kind of move many times


def test_neighbour_lists() -> None:
    free = np.ones((2, 3), dtype=bool)
    _, d = tp.free_cell_distances(free)
    nb = tp.neighbour_lists(d, 1)
    assert nb[0].tolist() == [1, 3, -1]  # corner (0,0): right and below
    assert sorted(nb[4][nb[4] >= 0].tolist()) == [1, 3, 5]


def _random_plans(n: int, seed: int) -> list[tuple[np.ndarray, list]]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        h, w = (int(x) for x in rng.integers(4, 13, size=2))
        k = int(rng.integers(1, 6))
        cfg = EnvConfig(height=h, width=w, n_static_obstacles=h * w // 8, n_agents=k)
        out.append(_plan(cfg, 2000 + i))
    return out


def _plan(cfg: EnvConfig, seed: int | list[int]) -> tuple[np.ndarray, list]:
    """The static map of a 1-env core reset with `seed` and its DARP paths after tail
    hand-over."""
    core = CoverageCore(cfg, 1)
    core.reset(seed)
    static, starts = core.world.static[0].copy(), core.world.agent_pos[0].copy()
    return static, hand_over_tails(static, darp_plan(static, starts)[1])


def test_improved_paths_are_valid_never_longer_and_deterministic() -> None:
    shorter = 0
    for static, paths in _random_plans(15, seed=4):
        out = tp.improve_team_paths(static, paths)
        assert out == tp.improve_team_paths(static, paths)
        assert max(len(p) for p in out) <= max(len(p) for p in paths)
        shorter += max(len(p) for p in out) < max(len(p) for p in paths)
        assert {c for p in out for c in p} == {(int(r), int(c)) for r, c in np.argwhere(~static)}
        for before, path in zip(paths, out, strict=True):
            assert path[0] == before[0]
            for (r0, c0), (r1, c1) in itertools.pairwise(path):
                assert abs(r0 - r1) + abs(c0 - c1) == 1
    assert shorter >= 3  # it does shorten plans (not only leave them alone)
    static, paths = _random_plans(1, seed=4)[0]
    assert tp.improve_team_paths(static, paths, max_cells=3) == paths  # too large: as is


def _comb() -> tuple[str, ...]:
    """A 1-cell corridor (row 1) with seven 1-cell dead-end corridors of 5 cells below."""
    grid = np.ones((8, 13), dtype=bool)
    grid[1, :] = False
    grid[2:7, ::2] = False
    return grid_to_layout(grid)


def _darp_ratios(layouts: list[tuple[str, ...]], k: int, seeds: list[int]) -> np.ndarray:
    ratios = []
    for layout, seed in zip(layouts, seeds, strict=True):
        cfg = EnvConfig(layout=layout, n_agents=k, n_static_obstacles=0, max_steps=300, window=5)
        core = CoverageCore(cfg, 1)
        core.reset([seed])
        bound = lower_bound(core.world.free_cells.copy(), k)[0]
        runs = [rollout(DarpPlanner(cfg), cfg, [seed], steps=250) for _ in range(2)]
        assert runs[0].steps_to_full[0] > 0, "not fully covered"
        assert runs[0].steps_to_full[0] == runs[1].steps_to_full[0]  # deterministic
        assert runs[0].collisions == 0 and runs[0].masked_actions == 0
        ratios.append(runs[0].steps_to_full[0] / bound)
    return np.array(ratios)


def test_darp_on_room_maps_with_one_cell_doors() -> None:
    # 16 x 16 floors of 4 x 4 rooms of 3 x 3 cells behind 1-cell walls and doors, 4 agents;
    # measured 1.22-1.30 x the bound (1.22-1.48 x without the joint path search)
    ratios = _darp_ratios([room_layout(rooms=4, room=3, seed=s) for s in range(4)], 4,
                          [1, 3, 5, 7])  # fmt: skip
    assert ratios.max() <= 1.35, ratios


def test_darp_on_one_cell_corridors() -> None:
    # dead-end corridors force walking back, which the simple bound ignores (each of the
    # 7 dead ends but the 3 where a path may end is walked twice: about 1.4 x at least);
    # measured 1.6-2.2 x the bound
    ratios = _darp_ratios([_comb()] * 4, 3, [1, 3, 5, 7])
    assert ratios.max() <= 2.25, ratios


def test_kick_keeps_a_partition_with_fixed_starts() -> None:
    rng = np.random.default_rng(1)
    kicked = 0
    for _ in range(40):
        d, n, k, st = _random_orders(rng, min_k=2)
        starts = [int(o[0]) for o in st.orders]
        for _ in range(5):
            longest = int(np.argmax(st.cost))
            touched = tp._kick(st, rng, 3)
            if touched is None:
                assert k < 2 or len(st.orders[longest]) < 3
                break
            kicked += 1
            assert touched[0] == longest and touched[1] != longest
            assert sorted(np.concatenate(st.orders).tolist()) == list(range(n))
            assert [int(o[0]) for o in st.orders] == starts
            cost = np.array([int(d[o[:-1], o[1:]].sum()) for o in st.orders])
            assert np.array_equal(cost, st.cost)  # tables refreshed
    assert kicked > 50


def _room_plans(n: int, k: int) -> list[tuple[np.ndarray, list]]:
    out = []
    for i in range(n):
        cfg = EnvConfig(layout=room_layout(rooms=5, room=3, seed=i), n_agents=k,
                        n_static_obstacles=0, window=5)  # fmt: skip
        out.append(_plan(cfg, [2 * i + 1]))
    return out


def test_kicks_on_room_maps_valid_deterministic_and_no_longer() -> None:
    shorter = 0
    for static, paths in _room_plans(4, k=5):
        plain = tp.improve_team_paths(static, paths)
        out = tp.improve_team_paths(static, paths, kicks=25)
        assert out == tp.improve_team_paths(static, paths, kicks=25)  # deterministic
        # the kicks start from the plain search's plan and keep the best: never longer
        assert max(len(p) for p in out) <= max(len(p) for p in plain)
        shorter += max(len(p) for p in out) < max(len(p) for p in plain)
        assert {c for p in out for c in p} == {(int(r), int(c)) for r, c in np.argwhere(~static)}
        for before, path in zip(paths, out, strict=True):
            assert path[0] == before[0]
            assert all(not static[r, c] for r, c in path)  # free cells only
            for (r0, c0), (r1, c1) in itertools.pairwise(path):
                assert abs(r0 - r1) + abs(c0 - c1) == 1
    assert shorter >= 2  # the kicks leave local optima on room maps


def test_make_planner_passes_options_to_the_class() -> None:
    cfg = EnvConfig(height=6, width=6, n_static_obstacles=3, n_agents=2)
    planner = make_planner("darp", cfg, seed=1, team_kicks=7)
    assert isinstance(planner, DarpPlanner) and planner.team_kicks == 7
    assert make_planner("darp", cfg).team_kicks == 0  # type: ignore[attr-defined]
    with pytest.raises(TypeError, match="bogus"):
        make_planner("greedy", cfg, bogus=1)


def test_team_kicks_is_validated() -> None:
    cfg = EnvConfig(height=6, width=6, n_agents=2)
    with pytest.raises(ValueError, match="team_kicks"):
        DarpPlanner(cfg, team_kicks=-1)


def _is_stretch(seg: list[int], tour: list[int]) -> bool:
    """Whether seg is a contiguous stretch of the closed `tour`, either way round."""
    if not seg:
        return True
    n = len(tour)
    at = tour.index(seg[0])
    fwd = [tour[(at + i) % n] for i in range(len(seg))]
    back = [tour[(at - i) % n] for i in range(len(seg))]
    return seg in (fwd, back)


def test_split_tour_cuts_the_tour_into_one_stretch_per_agent() -> None:
    rng = np.random.default_rng(3)
    for _ in range(60):
        free = _connected_free(rng)
        _, d = tp.free_cell_distances(free)
        n = len(d)
        k = int(rng.integers(1, min(5, n) + 1))
        starts = rng.choice(n, k, replace=False)
        tour = rng.permutation(n) if rng.random() < 0.5 else tp.nearest_order(d, int(starts[0]))
        orders = tp.split_tour(d, starts, tour)
        assert [o.tolist() for o in orders] == [o.tolist() for o in tp.split_tour(d, starts, tour)]
        assert [int(o[0]) for o in orders] == starts.tolist()
        assert sorted(np.concatenate(orders).tolist()) == list(range(n))  # a partition
        rest = [int(c) for c in tour if c not in set(starts.tolist())]
        for o in orders:
            assert _is_stretch(o[1:].tolist(), rest)
        if k == 1:  # one agent: the whole tour, from its nearer end
            assert len(orders[0]) == n


def test_split_tour_errors() -> None:
    _, d = tp.free_cell_distances(np.ones((2, 3), dtype=bool))
    with pytest.raises(ValueError, match="distinct"):
        tp.split_tour(d, np.array([1, 1]), np.arange(6))
    with pytest.raises(ValueError, match="distinct"):
        tp.split_tour(d, np.array([0, 6]), np.arange(6))
    with pytest.raises(ValueError, match="each of the 6 cell ids once"):
        tp.split_tour(d, np.array([0]), np.array([0, 1, 2, 3, 4, 4]))
    with pytest.raises(ValueError, match="at least one start"):
        tp.split_tour(d, np.array([], dtype=np.int64), np.arange(6))


def _assert_valid_plan(static: np.ndarray, paths: list, out: list) -> None:
    assert {c for p in out for c in p} == {(int(r), int(c)) for r, c in np.argwhere(~static)}
    for before, path in zip(paths, out, strict=True):
        assert path[0] == before[0]
        assert all(not static[r, c] for r, c in path)
        for (r0, c0), (r1, c1) in itertools.pairwise(path):
            assert abs(r0 - r1) + abs(c0 - c1) == 1


def test_split_plan_is_valid_deterministic_and_never_longer() -> None:
    for static, paths in _random_plans(15, seed=4) + _room_plans(4, k=5):
        plain = tp.improve_team_paths(static, paths)
        out = tp.improve_team_paths(static, paths, split=True)
        assert out == tp.improve_team_paths(static, paths, split=True)  # deterministic
        assert max(len(p) for p in out) <= max(len(p) for p in plain)  # the better is kept
        _assert_valid_plan(static, paths, out)


def test_split_plan_wins_on_a_small_room_map() -> None:
    # 16 x 16 floor of 4 x 4 rooms of 3 x 3 cells, 4 agents; the bound is 46 steps.
    # Measured: 56 steps from the DARP plan's descent alone, 53 with the split plan
    cfg = EnvConfig(layout=room_layout(rooms=4, room=3, seed=3), n_agents=4,
                    n_static_obstacles=0, window=5)  # fmt: skip
    static, paths = _plan(cfg, [7])
    plain = tp.improve_team_paths(static, paths)
    out = tp.improve_team_paths(static, paths, split=True)
    assert max(len(p) for p in out) < max(len(p) for p in plain)
    _assert_valid_plan(static, paths, out)
    # with kicks: never longer than the DARP plan's descent (the kicks start elsewhere)
    kicked = tp.improve_team_paths(static, paths, split=True, kicks=10)
    assert max(len(p) for p in kicked) <= max(len(p) for p in out)
    _assert_valid_plan(static, paths, kicked)


def test_split_plan_is_skipped_when_the_plan_meets_the_bound(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # an open 6 x 6 grid, 2 agents in opposite corners: DARP's paths meet the bound (17)
    cfg = EnvConfig(layout=("......",) * 6, n_agents=2, agent_starts=((0, 0), (5, 5)))
    static, paths = _plan(cfg, [1])
    assert max(len(p) - 1 for p in tp.improve_team_paths(static, paths)) == 17

    def fail(*args: object, **kwargs: object) -> None:
        raise AssertionError("split_tour ran")

    monkeypatch.setattr(tp, "split_tour", fail)
    assert tp.improve_team_paths(static, paths, split=True) == tp.improve_team_paths(static, paths)


def test_darp_planner_uses_the_split_plan_by_default() -> None:
    cfg = EnvConfig(layout=room_layout(rooms=4, room=3, seed=3), n_agents=4,
                    n_static_obstacles=0, window=5)  # fmt: skip
    static, paths = _plan(cfg, [7])
    lengths = {}
    for split in (True, False):
        planner = make_planner("darp", cfg, team_split=split)
        assert isinstance(planner, DarpPlanner) and planner.team_split is split
        core = CoverageCore(cfg, 1)
        planner.act(core.reset([7]), core.world)
        lengths[split] = max(len(p) for p in planner.paths(0))
        want = tp.improve_team_paths(static, paths, split=split)
        assert planner.paths(0) == want
    assert lengths[True] < lengths[False]
