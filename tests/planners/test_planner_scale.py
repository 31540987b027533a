"""Planners on maps beyond the all-pairs table: bounded BFS rows, the heap matching (same
picks as the full cost matrix), coverage of a generated warehouse, coarse-grid DARP."""

import numpy as np
import pytest
from planner_helpers import lower_bound, rollout
from scipy import ndimage

from covermarl.env import CoverageCore, EnvConfig
from covermarl.planners import darp_plan, make_planner
from covermarl.planners._distances import (
    UNREACHABLE,
    Distances,
    _match_dense,
    distances_from,
    match_targets,
)
from covermarl.planners.maps import block_layout, room_layout, warehouse_layout


def test_bounded_rows_are_exact_within_their_limit() -> None:
    rng = np.random.default_rng(1)
    passable = rng.random((40, 41)) > 0.25
    dist = Distances(max_rows=4, dense_cells=0)
    dist.set_map(passable)
    for cell in np.flatnonzero(passable.ravel())[:12]:
        full = distances_from(passable, [cell])[0]
        assert np.array_equal(dist.row(cell), full)
        fresh = Distances(dense_cells=0)
        fresh.set_map(passable)
        near = fresh.row(cell, limit=3)
        assert np.array_equal(near, np.where(full <= 3, full, UNREACHABLE))
        far = int(np.flatnonzero(passable.ravel())[-1])
        assert dist.toward(cell, far)[far] == full[far]
    assert len(dist._rows) <= 4  # bounded cache


def test_row_cache_keeps_boxes_within_its_byte_budget() -> None:
    rng = np.random.default_rng(2)
    passable = rng.random((50, 60)) > 0.25
    budget = 3 * passable.size * 2  # three whole-map uint16 rows
    dist = Distances(max_rows=1000, dense_cells=0, max_bytes=budget, max_hot_bytes=budget)
    dist.set_map(passable)
    cells = np.flatnonzero(passable.ravel())
    at = cells[::7]
    for cell in cells[:40]:
        full = distances_from(passable, [cell])[0]
        ball = dist.row(cell, limit=4)  # a ball: cached as its 9 x 9 box
        assert np.array_equal(ball, np.where(full <= 4, full, UNREACHABLE))
        assert np.array_equal(dist.row(cell), full)
        assert np.array_equal(dist.lookup(cell, at), full[at])
        assert dist.cached_bytes <= 3 * budget  # compact, plus 2 expanded rows (int32)
        assert not dist.row(cell).flags.writeable
    assert 1 <= len(dist._rows) <= 3 and len(dist._hot) <= 2
    for cell in cells[:3]:  # evicted rows come back exact
        assert np.array_equal(dist.row(cell), distances_from(passable, [cell])[0])
    with pytest.raises(ValueError, match="max_bytes"):
        Distances(max_bytes=0)


def test_heap_matching_equals_full_matrix_matching() -> None:
    rng = np.random.default_rng(0)
    for trial in range(80):
        h, w = (int(x) for x in rng.integers(3, 25, 2))
        passable = rng.random((h, w)) > 0.3
        cells = np.flatnonzero(passable.ravel())
        if cells.size < 3:
            continue
        k = int(rng.integers(1, min(8, cells.size)))
        src = rng.choice(cells, k, replace=False)
        cand = np.sort(rng.choice(cells, int(rng.integers(1, cells.size)), replace=False))
        spread = None if trial % 2 else (int(rng.integers(0, 4)), 1.0)
        bounded, dense = Distances(dense_cells=0), Distances(dense_cells=10**6)
        bounded.set_map(passable)
        dense.set_map(passable)
        radius = int(rng.integers(1, 5))
        got = match_targets(bounded, src, cand, spread=spread, radius=radius)
        assert np.array_equal(got, _match_dense(dense, src, cand, {}, spread)), trial


def test_fixed_maps_are_connected_and_sized() -> None:
    wh = warehouse_layout()
    assert (len(wh), len(wh[0])) == (63, 161)
    for layout in (wh, room_layout(), block_layout(3)):
        grid = np.array([[c == "#" for c in row] for row in layout])
        assert ndimage.label(~grid)[1] == 1
    blocks = np.array([[c == "#" for c in row] for row in block_layout(3)])
    assert blocks.sum() == 40
    quads = blocks.reshape(10, 2, 10, 2)
    assert (quads.all(axis=(1, 3)) == quads.any(axis=(1, 3))).all()  # 2x2-aligned


@pytest.mark.parametrize("name", ["greedy", "frontier", "darp"])
def test_planner_covers_a_generated_warehouse(name: str) -> None:
    # 21 x 41 = 861 cells: past the all-pairs size, so the bounded rows are used
    layout = warehouse_layout(shelf_rows=6, shelf_cols=3, shelf_len=9, aisle=2, margin=4)
    cfg = EnvConfig(layout=layout, n_agents=6, n_static_obstacles=0, max_steps=400, window=5)
    core = CoverageCore(cfg, 2)
    core.reset([3, 5])
    lb = lower_bound(core.world.free_cells.copy(), cfg.n_agents)
    out = rollout(make_planner(name, cfg), cfg, [3, 5], steps=int(3 * lb.max()))
    assert (out.steps_to_full > 0).all(), out.coverage
    assert (out.steps_to_full >= lb).all()
    assert out.collisions == 0 and out.masked_actions == 0


def test_coarse_darp_reaches_the_bound_on_block_maps() -> None:
    # starts in distinct 2x2 cells: regions of whole coarse cells, Hamiltonian STC paths
    static = np.array([[c == "#" for c in row] for row in block_layout(0)])
    starts = np.array([[0, 0], [0, 19], [19, 0], [19, 19], [10, 10]])
    if static[starts[:, 0], starts[:, 1]].any():
        pytest.skip("a start lies on a block")
    regions, paths = darp_plan(static, starts)
    sizes = np.bincount(regions[regions >= 0], minlength=5)
    assert [len(p) - 1 for p in paths] == (sizes - 1).tolist()  # no cell visited twice
    assert sizes.max() - sizes.min() <= 4  # within one coarse cell
    q = regions.reshape(10, 2, 10, 2)
    assert (q.max(axis=(1, 3)) == q.min(axis=(1, 3))).all()  # unions of coarse cells
