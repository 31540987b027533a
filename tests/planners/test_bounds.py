"""Makespan lower bounds (covermarl/planners/bounds.py) against the optimal makespan found by
exhaustive search on small maps, and on maps whose optimum is known by hand."""

from __future__ import annotations

import itertools
from collections import deque

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import ndimage

from covermarl.planners.bounds import UncoverableMapError, makespan_lower_bound, map_lower_bound


def _grid(rows: list[str]) -> np.ndarray:
    return np.array([[ch != "#" for ch in row] for row in rows])


def _optimal(free: np.ndarray, starts: list[tuple[int, int]]) -> int:
    """The optimal makespan of the relaxed problem (agents may share cells): BFS over (agent
    cells, covered set); agents are alike once started, so their cells are kept sorted."""
    cells = [tuple(c) for c in np.argwhere(free)]
    index = {c: i for i, c in enumerate(cells)}
    moves = [
        [index[q] for q in ((r, c), (r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)) if q in index]
        for r, c in cells
    ]
    full = (1 << len(cells)) - 1
    pos = tuple(sorted(index[s] for s in starts))
    mask = sum(1 << p for p in pos)
    if mask == full:
        return 0
    seen = {(pos, mask)}
    queue = deque([(pos, mask, 0)])
    while queue:
        pos, mask, t = queue.popleft()
        for nxt in itertools.product(*(moves[p] for p in pos)):
            m = mask
            for p in nxt:
                m |= 1 << p
            if m == full:
                return t + 1
            key = (tuple(sorted(nxt)), m)
            if key not in seen:
                seen.add(key)
                queue.append((key[0], m, t + 1))
    raise AssertionError("map not coverable")


@st.composite
def _small_maps(draw: st.DrawFn) -> tuple[np.ndarray, list[tuple[int, int]]]:
    k = draw(st.integers(1, 3))
    h, w = draw(st.integers(2, 4)), draw(st.integers(2, 4))
    blocked = draw(st.lists(st.booleans(), min_size=h * w, max_size=h * w))
    free = ~np.array(blocked).reshape(h, w) | (draw(st.floats(0, 1)) < 0.3)
    labels, n = ndimage.label(free)
    if n == 0:
        free[0, 0], labels, n = True, np.ones((h, w), int), 1
    sizes = np.bincount(labels.ravel())[1:]
    free = labels == 1 + int(np.argmax(sizes))
    limit = {1: 12, 2: 8, 3: 6}[k]
    cells = [tuple(int(x) for x in c) for c in np.argwhere(free)][:limit]
    keep = np.zeros_like(free)
    for c in cells:
        keep[c] = True
    labels, _ = ndimage.label(keep)  # the first `limit` cells may fall apart: keep one piece
    keep = labels == labels[cells[0]]
    cells = [c for c in cells if keep[c]]
    k = min(k, len(cells))
    order = draw(st.permutations(cells))
    return keep, list(order[:k])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_small_maps())
def test_bound_never_exceeds_the_optimum(case: tuple[np.ndarray, list[tuple[int, int]]]) -> None:
    free, starts = case
    bound = map_lower_bound(free, np.array(starts))
    assert bound.count == makespan_lower_bound(int(free.sum()), len(starts))
    assert min(bound.count, bound.layers, bound.colours, bound.dead_ends) >= 0
    assert bound.steps <= _optimal(free, starts)


def test_plus_shape_one_agent_is_exact() -> None:
    # four arms of two cells around the agent: three arms out and back (4 steps each, 2 of
    # them wasted), the last one out (2): 14 steps, the count bound says 8
    free = _grid(["##.##", "##.##", ".....", "##.##", "##.##"])
    bound = map_lower_bound(free, np.array([(2, 2)]))
    assert (bound.count, bound.wasted_steps, bound.dead_ends) == (8, 6, 14)
    assert bound.steps == _optimal(free, [(2, 2)]) == 14


def test_corridor_is_exact_by_distance() -> None:
    free = _grid([".........."])
    bound = map_lower_bound(free, np.array([(0, 0)]))
    assert bound.layers == bound.steps == 9
    two = map_lower_bound(free, np.array([(0, 4), (0, 5)]))  # ends 4 and 4 cells away
    assert two.steps == _optimal(free, [(0, 4), (0, 5)]) == 4


def test_room_behind_a_door() -> None:
    # a 3x3 room behind a 1-cell door over a 3-cell corridor; the room has 5 cells of the
    # corners' colour and 4 of the other, so the walks' colours decide the optimum
    free = _grid(["#...#", "#...#", "#...#", "##.##", "#...#"])
    side = map_lower_bound(free, np.array([(4, 1)]))
    assert (side.count, side.colours, side.wasted_steps) == (12, 14, 1)  # (4, 3): there, back
    middle = map_lower_bound(free, np.array([(4, 2)]))
    assert middle.wasted_steps == 2  # both corridor ends, one of them is the walk's end
    assert side.steps == _optimal(free, [(4, 1)]) == 14
    assert middle.steps == _optimal(free, [(4, 2)]) == 15
    assert map_lower_bound(free, np.array([(4, 1), (4, 3)])).steps <= 8


def test_dead_ends_without_ends_cost_their_closed_walks() -> None:
    # one agent between two 3x3 rooms, each behind a 1-cell door: one room can hold the
    # walk's end, the other (door included) costs a closed walk of 14 steps for 10 cells
    free = _grid(["###...###", "###...###", "###...###", "####.####", "####.####"])
    free = np.vstack([free, free[::-1][1:]])  # rooms at the top and the bottom, door column 4
    bound = map_lower_bound(free, np.array([(4, 4)]))
    assert (bound.count, bound.wasted_steps, bound.dead_ends) == (20, 4, 24)


@pytest.mark.parametrize(
    ("starts", "match"),
    [
        ([(0, 1)], "free cell"),
        ([(5, 0)], "free cell"),
        ([(0, 0), (0, 0)], "distinct"),
        ([(0, 0)], "unreachable"),
    ],
)
def test_bad_input_names_the_problem(starts: list[tuple[int, int]], match: str) -> None:
    free = _grid([".#.", ".#."])
    with pytest.raises(ValueError, match=match):
        map_lower_bound(free, np.array(starts))


def test_unreachable_cells_raise_their_own_error() -> None:
    with pytest.raises(UncoverableMapError, match="unreachable from every start"):
        map_lower_bound(_grid([".#.", ".#."]), np.array([(0, 0)]))


def test_no_start_is_an_error() -> None:
    with pytest.raises(ValueError, match="at least one start"):
        map_lower_bound(_grid([".."]), np.zeros((0, 2), int))
