"""Makespan lower bounds: the fewest steps in which any team of k agents can cover a map.

Every planner's makespan / lower-bound ratio is measured against these (`covermarl evaluate`
reports `makespan_lower_bound`, `covermarl bench planners` both). The bounds hold for the
relaxed problem (agents may share cells, no dynamic obstacles, no battery), so they hold for
the env too. One step of one agent covers at most one new cell, so with F free cells and the
k start cells covered at reset, T >= (F - k + W) / k where W counts the agent-steps that cover
nothing new ("wasted"). The bounds differ in what they prove about W and about when a cell
can be reached:

- `count`: ceil((F - k) / k) (W >= 0), which needs only F and k (`makespan_lower_bound`);
- `layers`: with D(x) the BFS distance from x to the nearest start, a cell is covered no
  earlier than step D(x), and at most k cells per step: T >= t - 1 + ceil(N_t / k) for every
  t >= 1, N_t = #{x : D(x) >= t} (t = 1 is `count`; the largest t gives T >= max D);
- `colours`: the grid is bipartite (colour = (row + col) mod 2) and a walk alternates colours,
  so in T steps an agent stands on its start's colour at floor(T/2) + 1 times and on the
  other at ceil(T/2): T is at least the least T at which the k agents' counts reach the
  free cells of each colour (maps of odd-sized rooms have more of one colour);
- `dead_ends`: T >= ceil((F - k + W) / k) with W from the map's dead ends, below.

**Dead ends.** Let v be a cut vertex and C a component of the map minus v holding no start
(a room behind a 1-cell door, a dead-end corridor). Every visit to C is an *excursion*
entered from v. If no agent's walk ends inside C, every excursion returns to v, and the
excursions joined end to end form one closed walk from v covering C, so their steps number
at least L*(C), the shortest closed walk from v through every cell of C; all but |C| of them
waste. L*(C) is found exactly by a BFS over (cell, visited set) when |C| <= `_EXACT_CELLS`,
otherwise bounded below by parity (the grid is bipartite: a closed walk from v of length L
stands on the other colour at its L/2 odd offsets and on v's colour at L/2 - 1 cells of C,
so L >= max(2 |C_other|, 2 |C_v| + 2)) and by nesting (components inside C cost their own
waste, plus 1 for the step back onto v). When walks do end inside C, only the waste of the
components inside C that hold no end is certain. The bound tracks, for each component, the
waste certain with at most e ends inside it (a min-plus sum over its sub-components), and at
the top takes the least total waste over every way to place the k walk ends. Components are
the block-cut tree's subtrees (`networkx.biconnected_components`): disjoint ones count
separately, and nested ones are what the recursion adds up.

The bounds are tested against exhaustive search of the optimal makespan on small maps
(tests/planners/test_bounds.py). Written here: no maintained library computes coverage
makespan bounds; networkx gives the block-cut structure.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from functools import lru_cache

import networkx as nx
import numpy as np
from scipy.sparse import csgraph

from covermarl.errors import CovermarlError
from covermarl.planners._distances import grid_graph

_EXACT_CELLS = 10  # components up to this size get the exact closed-walk length (2^10 states)


class UncoverableMapError(CovermarlError, ValueError):
    """Some free cell of the map is unreachable from every start: no plan covers it."""


def makespan_lower_bound(free_cells: int, n_agents: int) -> int:
    """ceil((free_cells - k) / k): steps any team of k needs to cover every free cell."""
    if n_agents < 1:
        raise ValueError(f"n_agents must be >= 1, got {n_agents}")
    return max(0, math.ceil((free_cells - n_agents) / n_agents))


@dataclass(frozen=True)
class MakespanBound:
    """The lower bounds of one map and start set (module docstring); `steps` is the best."""

    count: int
    """ceil((F - k) / k)."""
    layers: int
    """max over t of t - 1 + ceil(N_t / k) (distance layers from the starts)."""
    colours: int
    """Least T whose walks can stand on every free cell of each colour."""
    dead_ends: int
    """ceil((F - k + wasted_steps) / k)."""
    wasted_steps: int
    """Agent-steps the map's dead ends certainly waste, whatever the plan."""

    @property
    def steps(self) -> int:
        """The tightest of the three bounds."""
        return max(self.count, self.layers, self.colours, self.dead_ends)


def map_lower_bound(free: np.ndarray, starts: np.ndarray) -> MakespanBound:
    """Makespan lower bounds for covering the True cells of `free` (H,W) bool from `starts`
    (k,2) int (row, col) cells, one per agent.

    Raises ValueError for a start off the free cells or two agents on one start cell, and
    `UncoverableMapError` (a ValueError) for a free cell that no start can reach.
    """
    free = np.asarray(free, dtype=bool)
    starts = np.asarray(starts, dtype=np.int64).reshape(-1, 2)
    if free.ndim != 2:
        raise ValueError(f"free must be (H,W), got shape {free.shape}")
    h, w = free.shape
    k = len(starts)
    if k < 1:
        raise ValueError("need at least one start")
    inside = (starts[:, 0] >= 0) & (starts[:, 0] < h) & (starts[:, 1] >= 0) & (starts[:, 1] < w)
    if not inside.all() or not free[starts[:, 0], starts[:, 1]].all():
        raise ValueError(
            f"every start must be a free cell of the {h}x{w} map, got {starts.tolist()}"
        )
    flat_starts = starts[:, 0] * w + starts[:, 1]
    if len(set(flat_starts.tolist())) != k:
        raise ValueError(f"starts must be distinct cells, got {starts.tolist()}")
    n_free = int(free.sum())
    dist = _start_distances(free, flat_starts)
    if (dist[free] < 0).any():
        raise UncoverableMapError(
            "some free cells are unreachable from every start: no plan covers them"
        )
    count = makespan_lower_bound(n_free, k)
    n_at = np.bincount(dist[free])  # cells at distance t from the nearest start
    n_ge = np.cumsum(n_at[::-1])[::-1]  # N_t
    layers = max([0] + [t - 1 + math.ceil(int(n_ge[t]) / k) for t in range(1, len(n_ge))])
    colours = _colour_bound(free, starts, count)
    wasted = _dead_end_waste(free, set(flat_starts.tolist()), k)
    dead_ends = max(0, math.ceil((n_free - k + wasted) / k))
    return MakespanBound(
        count=count, layers=layers, colours=colours, dead_ends=dead_ends, wasted_steps=wasted
    )


def _colour_bound(free: np.ndarray, starts: np.ndarray, t: int) -> int:
    """Least T >= t at which walks from `starts` have enough times on each colour."""
    rows, cols = np.nonzero(free)
    even_cells = int(((rows + cols) % 2 == 0).sum())
    need = (even_cells, len(rows) - even_cells)
    on_even = int(((starts[:, 0] + starts[:, 1]) % 2 == 0).sum())
    k = len(starts)
    while True:
        same, other = t // 2 + 1, (t + 1) // 2  # times on the start's colour and the other
        if (
            on_even * same + (k - on_even) * other >= need[0]
            and on_even * other + (k - on_even) * same >= need[1]
        ):
            return t
        t += 1


def _start_distances(free: np.ndarray, flat_starts: np.ndarray) -> np.ndarray:
    """(H,W) int64 BFS distance of each cell to the nearest start over `free`; -1 where none
    (one multi-source search: scipy's `min_only`)."""
    d = csgraph.dijkstra(
        grid_graph(free), directed=False, unweighted=True, indices=flat_starts, min_only=True
    )
    return np.where(np.isinf(d), -1, d).astype(np.int64).reshape(free.shape)


def _grid_nx(free: np.ndarray) -> nx.Graph:
    """The 4-neighbour graph of the free cells (`_distances.grid_graph`), nodes = flat indices."""
    edges = grid_graph(free).tocoo()
    g = nx.Graph()
    g.add_nodes_from(np.flatnonzero(free.ravel()).tolist())
    g.add_edges_from(zip(edges.row.tolist(), edges.col.tolist(), strict=True))
    return g


def _minplus(a: list[int], b: list[int], cap: int) -> list[int]:
    """Min-plus sum of two non-increasing 'waste with at most e ends' vectors, e <= cap (a
    vector's last entry holds for every larger e)."""
    n = min(len(a) + len(b) - 1, cap + 1)
    out = [a[min(i, len(a) - 1)] + b[0] for i in range(n)]
    for i in range(min(n, len(a))):
        for j in range(1, min(len(b), n - i)):
            out[i + j] = min(out[i + j], a[i] + b[j])
    for i in range(1, n):  # at most e ends
        out[i] = min(out[i], out[i - 1])
    return out


def _dead_end_waste(free: np.ndarray, starts: set[int], k: int) -> int:
    """W of the module docstring: the least waste the start-free dead ends force."""
    g = _grid_nx(free)
    w = free.shape[1]
    blocks = [frozenset(b) for b in nx.biconnected_components(g)]
    blocks_of: dict[int, list[int]] = {}
    for j, cells in enumerate(blocks):
        for v in cells:
            blocks_of.setdefault(v, []).append(j)
    cuts = {v for v, bs in blocks_of.items() if len(bs) > 1}
    # root each connected piece of the block-cut tree at a start: at the start's block, or,
    # when the start is a cut vertex, at the start itself (its blocks all hang from it)
    parent_cut: dict[int, int | None] = {}  # block -> the cut vertex joining it to its parent
    children: dict[int, list[int]] = {}
    roots: list[int] = []
    order: list[int] = []  # blocks, parents before children
    for s in sorted(starts):
        here = [b for b in blocks_of.get(s, []) if b not in parent_cut]
        if not here:
            continue  # a piece already rooted at another start (or a lone cell)
        for b in here:
            parent_cut[b] = s if s in cuts else None
        roots += here
        stack = here[::-1]
        while stack:
            b = stack.pop()
            order.append(b)
            children[b] = []
            for u in sorted(blocks[b] & cuts):
                for c in blocks_of[u]:
                    if c not in parent_cut:
                        parent_cut[c] = u
                        children[b].append(c)
                        stack.append(c)
    n_cells: dict[int, int] = {}
    n_even: dict[int, int] = {}  # subtree cells with (row + col) even
    has_start: dict[int, bool] = {}
    for b in reversed(order):
        own = set(blocks[b]) - {parent_cut[b]}
        n_cells[b] = len(own) + sum(n_cells[c] for c in children[b])
        n_even[b] = sum(1 for x in own if sum(divmod(x, w)) % 2 == 0)
        n_even[b] += sum(n_even[c] for c in children[b])
        has_start[b] = bool(own & starts) or any(has_start[c] for c in children[b])
    waste: dict[int, list[int]] = {}  # start-free block -> waste with at most e ends inside
    for b in reversed(order):
        v = parent_cut[b]
        if has_start[b] or v is None:
            continue
        inner = [0]
        for c in children[b]:
            inner = _minplus(inner, waste[c], k)
        if n_cells[b] <= _EXACT_CELLS:
            comp = _subtree(b, blocks, parent_cut, children)
            own_waste = _closed_walk(_shape(comp, v, w)) - len(comp)
        else:  # parity: L >= max(2 |other colour|, 2 |v's colour| + 2)
            same = n_even[b] if sum(divmod(v, w)) % 2 == 0 else n_cells[b] - n_even[b]
            other = n_cells[b] - same
            own_waste = max(2 * other, 2 * same + 2) - n_cells[b]
        waste[b] = [max(own_waste, 1 + inner[0])] + (inner[1:] if len(inner) > 1 else [0])
    # top level: the highest start-free subtrees (start-free roots, and start-free children
    # of blocks that hold a start)
    top = [b for b in roots if not has_start[b]]
    top += [c for b in order if has_start[b] for c in children[b] if not has_start[c]]
    total = [0]
    for b in top:
        total = _minplus(total, waste[b], k)
    return total[min(k, len(total) - 1)]


def _subtree(
    b: int,
    blocks: list[frozenset[int]],
    parent_cut: dict[int, int | None],
    children: dict[int, list[int]],
) -> set[int]:
    """Cells of block b's subtree in the block-cut tree, less b's parent cut vertex."""
    out: set[int] = set()
    stack = [b]
    while stack:
        c = stack.pop()
        out |= blocks[c]
        stack.extend(children[c])
    cut = parent_cut[b]
    if cut is not None:
        out.discard(cut)
    return out


_Shape = tuple[tuple[int, int], tuple[tuple[int, int], ...]]


def _shape(comp: set[int], v: int, width: int) -> _Shape:
    """Translation-free key of (v, comp): v's cell and the component's cells relative to the
    component's top-left corner (the closed-walk length depends on nothing else)."""
    rc = [divmod(x, width) for x in comp]
    vr, vc = divmod(v, width)
    r0 = min([r for r, _ in rc] + [vr])
    c0 = min([c for _, c in rc] + [vc])
    return (vr - r0, vc - c0), tuple(sorted((r - r0, c - c0) for r, c in rc))


@lru_cache(maxsize=4096)
def _closed_walk(key: _Shape) -> int:
    """Length of the shortest closed walk from key's v through every cell of key's component
    (BFS over (cell, visited set))."""
    v, comp = key
    nodes = [v, *comp]
    index = {p: i for i, p in enumerate(nodes)}
    nbrs = [
        [index[q] for q in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)) if q in index]
        for r, c in nodes
    ]
    full = (1 << len(comp)) - 1
    seen = {(0, 0)}
    queue = deque([(0, 0, 0)])
    while queue:
        node, mask, steps = queue.popleft()
        for n in nbrs[node]:
            m = mask | (1 << (n - 1)) if n else mask
            if n == 0 and m == full:
                return steps + 1
            if (n, m) not in seen:
                seen.add((n, m))
                queue.append((n, m, steps + 1))
    raise ValueError("component not connected to its cut vertex")
