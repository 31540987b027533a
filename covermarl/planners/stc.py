"""Spanning Tree Coverage (Gabriely & Rimon 2001) of one region on the 2x2 coarse grid.

The grid is split into 2x2 coarse cells (the last coarse row/column hangs off the grid when H
or W is odd). A minimum spanning tree joins the coarse cells that hold at least one cell of the
region, and the path circumnavigates the tree on the fine grid (each fine cell of a tree coarse
cell once, the tree kept on one side), which is the classic STC cycle.

**Fallback for partial coarse cells** (blocked sub-cells, cells of other regions, sub-cells off
an odd-sized grid): the circumnavigation simply skips sub-cells outside the region, and any two
consecutive kept cells that are not 4-neighbours are joined by a BFS shortest path *inside the
region* (the region is connected, so such a path exists). Tree edges are weighted 1 + the
number of missing sub-cells at the crossing, so the tree prefers clean crossings and the
repairs stay short. Every region cell belongs to some tree coarse cell, so the path visits
every cell of the region, and consecutive path cells are 4-neighbours by construction. The
cycle is opened at the agent's start cell either way round; a third candidate visits the
nearest unvisited cell each time (ties: the one with fewest unvisited neighbours, Warnsdorff's
rule). The shortest of the three is improved by 2-opt and Or-opt moves within a window along
the order (`_WINDOW`, `_OR_WINDOW`, at most `_ROUNDS` moves), so a region of n cells costs
O(n * window) per move, not O(n^2). The work is done on the region's bounding box.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import csgraph

from covermarl.planners._grid import UNREACHABLE, bfs_path, grid_graph

Cell = tuple[int, int]


def _coarse_tree(present: np.ndarray, region_pad: np.ndarray) -> list[tuple[int, int]]:
    """Edges (a, b) of a minimum spanning tree over the coarse cells `present` (H2,W2) bool,
    as flat coarse indices; `region_pad` (2*H2, 2*W2) bool weighs each crossing."""
    h2, w2 = present.shape
    src: list[int] = []
    dst: list[int] = []
    wt: list[float] = []
    for i in range(h2):
        for j in range(w2):
            if not present[i, j]:
                continue
            r, c = 2 * i, 2 * j
            if j + 1 < w2 and present[i, j + 1]:
                crossing = region_pad[r : r + 2, c + 1 : c + 3]  # A.TR, A.BR, B.TL, B.BL
                src.append(i * w2 + j)
                dst.append(i * w2 + j + 1)
                wt.append(1.0 + float((~crossing).sum()))
            if i + 1 < h2 and present[i + 1, j]:
                crossing = region_pad[r + 1 : r + 3, c : c + 2]  # A.BL, A.BR, B.TL, B.TR
                src.append(i * w2 + j)
                dst.append((i + 1) * w2 + j)
                wt.append(1.0 + float((~crossing).sum()))
    n = h2 * w2
    graph = sparse.csr_matrix((wt, (src, dst)), shape=(n, n))
    tree = csgraph.minimum_spanning_tree(graph).tocoo()
    return [(int(a), int(b)) for a, b in zip(tree.row, tree.col, strict=True)]


def stc_cycle(region: np.ndarray) -> list[Cell]:
    """The STC circumnavigation of `region` (H,W) bool, as a closed cycle of sub-cells of the
    padded (2*ceil(H/2), 2*ceil(W/2)) grid (first cell not repeated at the end). Sub-cells
    outside the region are included; `stc_path` filters and repairs them."""
    h, w = region.shape
    h2, w2 = (h + 1) // 2, (w + 1) // 2
    pad = np.zeros((2 * h2, 2 * w2), dtype=bool)
    pad[:h, :w] = region
    present = np.asarray(pad.reshape(h2, 2, w2, 2).any(axis=(1, 3)))
    if not present.any():
        raise ValueError("region has no cells")
    wp = 2 * w2

    def sub(i: int, j: int, dr: int, dc: int) -> int:
        return (2 * i + dr) * wp + 2 * j + dc

    # each coarse cell starts as a loop of its 4 sub-cells; a tree edge replaces the two
    # facing sides of its cells by two crossing edges, which keeps every degree at 2
    edges: set[tuple[int, int]] = set()

    def key(a: int, b: int) -> tuple[int, int]:
        return (a, b) if a < b else (b, a)

    for i, j in zip(*np.nonzero(present), strict=True):
        i, j = int(i), int(j)
        tl, tr, bl, br = sub(i, j, 0, 0), sub(i, j, 0, 1), sub(i, j, 1, 0), sub(i, j, 1, 1)
        edges.update({key(tl, tr), key(tr, br), key(br, bl), key(bl, tl)})
    for a, b in _coarse_tree(present, pad):
        (ia, ja), (ib, jb) = divmod(min(a, b), w2), divmod(max(a, b), w2)
        if ia == ib:  # horizontal: A left of B
            edges.discard(key(sub(ia, ja, 0, 1), sub(ia, ja, 1, 1)))
            edges.discard(key(sub(ib, jb, 0, 0), sub(ib, jb, 1, 0)))
            edges.add(key(sub(ia, ja, 0, 1), sub(ib, jb, 0, 0)))
            edges.add(key(sub(ia, ja, 1, 1), sub(ib, jb, 1, 0)))
        else:  # vertical: A above B
            edges.discard(key(sub(ia, ja, 1, 0), sub(ia, ja, 1, 1)))
            edges.discard(key(sub(ib, jb, 0, 0), sub(ib, jb, 0, 1)))
            edges.add(key(sub(ia, ja, 1, 0), sub(ib, jb, 0, 0)))
            edges.add(key(sub(ia, ja, 1, 1), sub(ib, jb, 0, 1)))
    adj: dict[int, list[int]] = {}
    for a, b in edges:
        adj.setdefault(a, []).append(b)
        adj.setdefault(b, []).append(a)
    first = min(adj)
    cycle = [first]
    prev, cur = first, min(adj[first])
    while cur != first:
        cycle.append(cur)
        a, b = adj[cur]
        prev, cur = cur, (b if a == prev else a)
    if len(cycle) != len(adj):
        raise AssertionError("STC construction did not give a single cycle")
    return [divmod(c, wp) for c in cycle]


def _order_cost(order: np.ndarray, d: np.ndarray) -> int:
    """Steps to visit `order` (n,) (indices into d) in turn: the sum of hop distances."""
    return int(d[order[:-1], order[1:]].sum())


_WINDOW = 64  # moves only reach this far along the order (full search on short orders)
_OR_WINDOW = 16  # the same for segment moves (they pay off locally; 4 gathers per entry)
_ROUNDS = 150  # at most so many improving moves per order


def _two_opt(order: np.ndarray, d: np.ndarray, window: int = _WINDOW) -> bool:
    """Apply the best segment reversal a[i+1..j] (j - i <= `window`) of the open path `order`
    (first cell fixed) if it shortens it; returns whether it did. O(n * window) per move."""
    n = len(order)
    if n < 3:
        return False
    a = order
    edge = np.append(d[a[:-1], a[1:]], 0)  # edge[j] = d(a_j, a_j+1), 0 at the end
    i = np.arange(n - 1)[:, None]
    j = i + np.arange(1, min(window, n - 1) + 1)[None, :]  # (n-1, L)
    valid = j <= n - 1
    j = np.minimum(j, n - 1)
    after = np.minimum(j + 1, n - 1)
    nxt = np.where(j + 1 <= n - 1, d[a[i + 1], a[after]], 0)
    # reversing a[i+1..j]: edges (i,i+1), (j,j+1) become (i,j), (i+1,j+1)
    delta = np.where(valid, d[a[i], a[j]] + nxt - edge[i] - edge[j], 0)
    best = int(np.argmin(delta))  # ties: lowest i, then lowest j
    bi, bo = divmod(best, delta.shape[1])
    if delta[bi, bo] >= 0:
        return False
    bj = int(j[bi, bo])
    order[bi + 1 : bj + 1] = order[bi + 1 : bj + 1][::-1].copy()
    return True


def _or_opt(order: np.ndarray, d: np.ndarray, max_len: int = 3, window: int = _OR_WINDOW) -> bool:
    """Apply the best move of a segment of 1..max_len cells (either way round) to another
    place at most `window` positions away in the open path `order` (first cell fixed) if it
    shortens it. O(n * window) per move."""
    n = len(order)
    a = order
    edge = np.zeros(n, dtype=np.int64)  # edge[j] = d(a_j, a_j+1), 0 at the end
    edge[: n - 1] = d[a[:-1], a[1:]]
    best = (0, -1, -1, -1, False)  # (delta, i, length, j, reversed)
    for length in range(1, min(max_len, n - 1) + 1):
        i = np.arange(1, n - length + 1)  # segment a[i..end], never the fixed first cell
        end = i + length - 1
        after = np.minimum(end + 1, n - 1)
        has_after = end + 1 < n
        saved = d[a[i - 1], a[i]] + np.where(
            has_after, d[a[end], a[after]] - d[a[i - 1], a[after]], 0
        )  # (S,)
        # insertion points j (the segment goes between a_j and a_j+1), in increasing order
        offs = np.r_[np.arange(-window - 1, -1), np.arange(length, length + window)]
        j = i[:, None] + offs[None, :]  # (S, 2L)
        ok = (j >= 0) & (j <= n - 1)
        j = np.clip(j, 0, n - 1)
        j1 = np.minimum(j + 1, n - 1)
        last_pos = j == n - 1

        # (S,2L): cost of putting the segment (first..last) between a_j and a_j+1
        tail_f = np.where(last_pos, 0, d[a[end][:, None], a[j1]] - edge[j])
        tail_r = np.where(last_pos, 0, d[a[i][:, None], a[j1]] - edge[j])
        forward = d[a[i][:, None], a[j]] + tail_f
        backward = d[a[end][:, None], a[j]] + tail_r
        for rev, add in ((False, forward), (True, backward)):
            delta = np.where(ok, add - saved[:, None], 0)
            s_, o = divmod(int(np.argmin(delta)), delta.shape[1])
            if delta[s_, o] < best[0]:
                best = (int(delta[s_, o]), int(i[s_]), length, int(j[s_, o]), rev)
    gain, i0, length, jb, rev = best
    if gain >= 0:
        return False
    seg = order[i0 : i0 + length].copy()
    if rev:
        seg = seg[::-1]
    rest = np.concatenate([order[:i0], order[i0 + length :]])
    at = jb + 1 if jb < i0 else jb + 1 - length  # position in `rest` after a_j
    order[:] = np.concatenate([rest[:at], seg, rest[at:]])
    return True


def nearest_order(d: np.ndarray, first: int) -> np.ndarray:
    """A visiting order (n,) of all n cells of the distance matrix d (n,n) from `first`: always
    to the nearest unvisited cell, among equally near ones to the one with the fewest unvisited
    4-neighbours (Warnsdorff's rule: cells that would be stranded go first), then the lowest
    index (d's cells are in STC cycle order, so ties follow the cycle)."""
    n = len(d)
    adj = d == 1
    free_nb = adj.sum(1).astype(np.int64)  # unvisited neighbours of each cell
    seen = np.zeros(n, dtype=bool)
    out = np.empty(n, dtype=np.int64)
    cur = first
    big = np.iinfo(np.int64).max // 4
    for step in range(n):
        out[step] = cur
        seen[cur] = True
        free_nb[adj[cur]] -= 1
        if step == n - 1:
            break
        key = np.where(seen, big, d[cur].astype(np.int64) * (n + 8) * 8 + free_nb * (n + 8))
        cur = int(np.argmin(key))
    return out


def improve_order(order: np.ndarray, d: np.ndarray, max_rounds: int = 500) -> np.ndarray:
    """Shorten an open visiting order (n,) of indices into the distance matrix d (n',n'),
    first element fixed, by best-improvement 2-opt and Or-opt moves until neither helps or
    `max_rounds` moves were made. Deterministic; returns a new array."""
    out = np.array(order, dtype=np.int64)
    for _ in range(max_rounds):
        if not (_two_opt(out, d) or _or_opt(out, d)):
            break
    return out


def _repair(cells: list[Cell], region: np.ndarray) -> list[Cell]:
    """Join consecutive cells that are not 4-neighbours by BFS paths inside `region`."""
    w = region.shape[1]
    allowed = region.ravel()
    out = [cells[0]]
    for nxt in cells[1:]:
        r, c = out[-1]
        if abs(nxt[0] - r) + abs(nxt[1] - c) == 1:
            out.append(nxt)
            continue
        hop = bfs_path(allowed, r * w + c, nxt[0] * w + nxt[1], w)
        out.extend(divmod(x, w) for x in hop[1:])
    return out


def _region_distances(region: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """(n,n) int32 BFS distances inside `region` (H,W) between its cells `flat` (n,), on a
    graph of the region's cells only (a search costs the region, not its bounding box)."""
    g = grid_graph(region)
    sub_g = g[flat][:, flat]
    d = csgraph.shortest_path(sub_g, method="D", directed=False, unweighted=True)
    return np.where(np.isinf(d), UNREACHABLE, d).astype(np.int32)


def stc_path(region: np.ndarray, start: Cell, improve: bool = True) -> list[Cell]:
    """Coverage path of `region` (H,W) bool (one 4-connected region) from `start` (a region
    cell): a list of (row, col), every region cell at least once, consecutive cells
    4-neighbours, starting at `start`. improve: shorten the visiting order by 2-opt/Or-opt
    (see the module docstring for the method)."""
    region = np.asarray(region, dtype=bool)
    start = (int(start[0]), int(start[1]))
    h, w = region.shape
    if not (0 <= start[0] < h and 0 <= start[1] < w) or not region[start]:
        raise ValueError(f"start {start} is not a cell of the region")
    if ndimage.label(region)[1] != 1:
        raise ValueError("region is not one 4-connected set of cells")
    # work on the bounding box (corner on even coordinates, so the coarse grid stays aligned)
    rows, cols = np.nonzero(region)
    r0, c0 = int(rows.min()) & ~1, int(cols.min()) & ~1
    box = region[r0 : int(rows.max()) + 1, c0 : int(cols.max()) + 1]
    path = _box_path(box, (start[0] - r0, start[1] - c0), improve)
    return [(r + r0, c + c0) for r, c in path]


def _box_path(region: np.ndarray, start: Cell, improve: bool) -> list[Cell]:
    """`stc_path` of a connected `region` (H,W) bool that fills its box."""
    h, w = region.shape
    kept = [c for c in stc_cycle(region) if c[0] < h and c[1] < w and region[c]]
    s = kept.index(start)
    flat = np.array([r * w + c for r, c in kept], dtype=np.int64)
    d = _region_distances(region, flat)  # (n,n) BFS distances inside the region
    # the STC cycle either way round and the nearest-cell order; only the shortest of them
    # is improved (improving all three cost 3x the time for rarely a shorter path)
    orders = [
        np.r_[s:len(kept), 0:s],
        np.r_[s, s - 1 : -1 : -1, len(kept) - 1 : s : -1],
        nearest_order(d, s),
    ]  # fmt: skip
    best = min(orders, key=lambda o: _order_cost(o, d))  # ties: the first
    if improve:
        best = improve_order(best, d, max_rounds=_ROUNDS)
    return _repair([kept[i] for i in best], region)
