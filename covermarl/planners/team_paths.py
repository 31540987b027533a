"""Joint improvement of the agents' coverage paths: a min-max multi-agent path local search.

DARP divides the map region by region and STC covers each region on its own, so on maps of
odd-sized rooms behind 1-cell doors the paths pay for regions that cut rooms, dead-end rooms
in the middle of a path, and regions of unequal cost. This pass works on all the paths at
once, across region borders.

**Orders**: each agent's path becomes its *order*, the free cells it covers first (start
first; a cell on several paths goes to the path that reaches it soonest). Walking an order
costs the sum of the BFS distances (on the static map) between consecutive cells; that is
the path length once consecutive cells are joined by shortest paths (`improve_team_paths`
returns paths of 4-neighbour steps again).

**Moves**, with candidates from neighbour lists (cells within `radius` BFS steps of a cell, so
each evaluation is O(N * candidates), not O(N^2)):

- 2-opt inside a path (reverse a stretch, or the whole tail, of an order);
- Or-opt: move a segment of 1..`seg_max` cells (`seg_max` ~ a room), either way round, to
  another place in the same or another order: beside a cell near the segment's ends, or at
  the end of any order;
- tail exchange (2-opt*): two orders swap their tails, or one hands its tail (either way
  round) to the end of another.

The orders take turns (costliest first): each makes the move, among those that take cells
out of it or cut it, that lowers the sum of squared order costs most (the makespan is the
longest order; squares make shortening a long order worth more than a short one, so load
flows from long orders to short ones). An order is looked at again once a move touched
it, and once more after the others settled; the search ends when no order has an
improving move or after `max_moves` moves.
**Iterated search** (`kicks` rounds): the best plan so far is perturbed (`_kick`: a random
segment of up to 2 `seg_max` cells leaves the longest order for its cheapest place in one of
the two orders it would leave cheapest), the search descends again from the two touched
orders, and the plan with the lowest (longest, sum of squared) order costs is kept. Room
floors gain most (docs/evaluation.md, `covermarl bench planners --maps rooms`); each kick
costs about one descent over two orders.
The plan whose longest order is shortest among those seen is returned, so the result is
never longer than the input. Deterministic (ties: the lowest position, then the first
candidate).

**Second plan: tour splitting** (`split=True` of `improve_team_paths`; Frederickson-style
k-TSP splitting): one covering tour of all cells (`stc.nearest_order` from the first
agent's start, read as a closed tour without the start cells) is cut into k contiguous
stretches, one per agent, each walked from its nearer end (`split_tour`): the cuts come
from a bisection on the longest (BFS steps from the agent's start to the stretch + the
stretch's own steps), each candidate makespan checked by a greedy cut
(`_greedy_cuts`: the agent that reaches farthest takes the next stretch) from 16 first
cuts spread along the tour. Those orders get the same descent as the input's; the plan
with the lower (longest, sum of squared) order costs is kept (ties: the input's), and the
`kicks` then start from it. Stretches of a tour follow rooms, where regions of a division
cut them, and two descents from unrelated plans end in different local optima: on room
floors the kept plan is the split one about half the time. The split plan is skipped
when the descended input already meets the bound ceil((N - k) / k) (nothing is shorter).
With kicks = 0 the result is never longer than without the split plan; with kicks, never
longer than the input's descent (the kicks start from another plan).

Memory: the all-pairs distances of the N free cells, N^2 int32 (64 MB at 4,096 cells);
maps above `max_cells` free cells are returned unchanged.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.sparse import csgraph

from covermarl.planners._distances import grid_graph
from covermarl.planners.bounds import makespan_lower_bound
from covermarl.planners.stc import nearest_order

Cell = tuple[int, int]


def free_cell_distances(free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices (N,) of the free cells of `free` (H,W) bool and their all-pairs BFS
    distances (N,N) int32 (cells in different components: a large value, 1 << 20)."""
    cells = np.flatnonzero(free.ravel())
    g = grid_graph(free)[cells][:, cells]
    d = csgraph.shortest_path(g, method="D", directed=False, unweighted=True)
    return cells, np.where(np.isinf(d), 1 << 20, d).astype(np.int32)


def neighbour_lists(d: np.ndarray, radius: int = 1) -> np.ndarray:
    """(N,m) int64: the cells within `radius` steps of each cell by the distances d (N,N)
    (not the cell itself), in increasing index order, padded with -1."""
    near = (d <= radius) & (d > 0)
    n = len(d)
    out = np.full((n, max(int(near.sum(1).max(initial=0)), 1)), -1, dtype=np.int64)
    rows, cols = np.nonzero(near)  # row-major: grouped by row, columns ascending
    first = np.searchsorted(rows, np.arange(n))
    out[rows, np.arange(rows.size) - first[rows]] = cols
    return out


class _Orders:
    """k orders (local cell ids) and the position tables every move evaluation reads."""

    def __init__(self, orders: list[np.ndarray], d: np.ndarray) -> None:
        self.orders = [np.asarray(o, dtype=np.int64) for o in orders]
        self.d = d
        self.refresh()

    def refresh(self) -> None:
        """Rebuild the tables after a move. Positions g index the concatenated orders."""
        k = len(self.orders)
        self.lens = np.array([len(o) for o in self.orders], dtype=np.int64)
        self.cat = np.concatenate(self.orders)
        n = self.cat.size
        self.off = np.r_[0, np.cumsum(self.lens)[:-1]].astype(np.int64)
        self.pid = np.repeat(np.arange(k), self.lens)  # order of each position
        self.idx = np.arange(n) - self.off[self.pid]  # index inside its order
        self.ends = self.off + self.lens - 1  # last position of each order
        self.has_next = self.idx < self.lens[self.pid] - 1
        self.gpos = np.empty(n, dtype=np.int64)
        self.gpos[self.cat] = np.arange(n)  # position of each cell
        edge = np.zeros(n, dtype=np.int64)  # steps from position g to g + 1 (0 at an end)
        edge[:-1] = self.d[self.cat[:-1], self.cat[1:]]
        edge[~self.has_next] = 0
        self.edge = edge
        run = np.cumsum(edge) - edge
        self.cum = run - run[self.off[self.pid]]  # steps from the order's start to g
        self.cost = np.add.reduceat(edge, self.off) if n else np.zeros(k, dtype=np.int64)
        self.nxt = np.minimum(np.arange(n) + 1, n - 1)


_Move = tuple[str, int, int, int, bool]  # (kind, a, b, c, reversed)


class _Best:
    """The best move seen during one evaluation (lowest change of sum of squares < 0)."""

    def __init__(self) -> None:
        self.gain = 0
        self.move: _Move | None = None

    def offer(self, delta: np.ndarray, describe: Callable[[int], _Move]) -> None:
        if delta.size == 0:
            return
        at = int(np.argmin(delta))
        if delta.flat[at] < self.gain:
            self.gain = int(delta.flat[at])
            self.move = describe(at)


def _square_delta(
    cost: np.ndarray, s: np.ndarray, new_s: np.ndarray, q: np.ndarray, new_q: np.ndarray
) -> np.ndarray:
    """Change of sum(cost^2) when order s costs new_s and order q new_q (q == s: one)."""
    ds = new_s * new_s - cost[s] * cost[s]
    return ds + np.where(s == q, 0, new_q * new_q - cost[q] * cost[q])


_NONE = np.iinfo(np.int64).max


def _best_move(st: _Orders, nb: np.ndarray, seg_max: int, source: int) -> tuple[int, _Move | None]:
    """The improving move of largest gain among the moves that take cells out of (or cut)
    order `source` (module docstring) and its change of the sum of squared order costs
    (0 and None when none improves)."""
    d, cat, pid, edge, cum, cost, gpos, nxt = (
        st.d, st.cat, st.pid, st.edge, st.cum, st.cost, st.gpos, st.nxt,
    )  # fmt: skip
    k = cost.size
    has_next = st.has_next
    best = _Best()
    mine = np.arange(st.off[source], st.ends[source] + 1)  # positions of the source order

    # 2-opt inside an order: reverse positions lo+1..hi (a_lo near a_hi, or a_lo+1 near a_hi+1)
    g = mine[has_next[mine]]
    for cand, shift in ((nb[cat[g]], 0), (nb[cat[g + 1]], -1)):
        j = np.where(cand >= 0, gpos[np.maximum(cand, 0)] + shift, -1)
        lo, hi = np.minimum(g[:, None], j), np.maximum(g[:, None], j)
        ok = (cand >= 0) & (lo >= 0) & (hi > lo + 1) & (pid[np.maximum(lo, 0)] == pid[hi])
        lo, hi = np.where(ok, lo, 0), np.where(ok, hi, 0)
        change = (
            d[cat[lo], cat[hi]]
            + np.where(has_next[hi], d[cat[lo + 1], cat[nxt[hi]]] - edge[hi], 0)
            - edge[lo]
        )
        s = pid[lo]
        delta = np.where(ok, _square_delta(cost, s, cost[s] + change, s, cost[s]), _NONE)

        def reversal(a: int, lo: np.ndarray = lo, hi: np.ndarray = hi) -> _Move:
            return ("rev", int(lo.flat[a]), int(hi.flat[a]), 0, False)

        best.offer(delta, reversal)
    # ... and the whole tail after g
    end = st.ends[pid[g]]
    s = pid[g]
    new = cost[s] + d[cat[g], cat[end]] - edge[g]
    delta = np.where(end > g + 1, _square_delta(cost, s, new, s, new), _NONE)
    best.offer(delta, lambda a: ("rev", int(g[a]), int(end[a]), 0, False))

    # Or-opt: the segment at positions g..e (never an order's start) goes after position j;
    # all segment lengths at once (few large array operations, not many small ones)
    lengths = np.arange(1, seg_max + 1)
    gs = np.repeat(mine[1:], seg_max)
    e = gs + np.tile(lengths - 1, max(mine.size - 1, 0))
    keep = e <= st.ends[source]
    gs, e = gs[keep], e[keep]
    if gs.size:
        s = np.full((gs.size, 1), source)
        removed = (-edge[gs - 1] - edge[e] + np.where(has_next[e], d[cat[gs - 1], cat[nxt[e]]], 0))[
            :, None
        ]
        inner = (cum[e] - cum[gs])[:, None]  # the segment's own steps move with it
        near_first, near_last = nb[cat[gs]], nb[cat[e]]
        at_first = gpos[np.maximum(near_first, 0)]
        at_last = gpos[np.maximum(near_last, 0)]
        ends = np.broadcast_to(st.ends[None, :], (gs.size, k))
        for rev in (False, True):
            # the segment enters beside a cell near its entry end and leaves beside one near
            # its exit end: insert after that cell, or before it; or at an order's end
            entry, exit_ = (e, gs) if rev else (gs, e)
            at_entry, at_exit = (at_last, at_first) if rev else (at_first, at_last)
            ok_entry, ok_exit = (near_last, near_first) if rev else (near_first, near_last)
            j = np.concatenate(
                [
                    np.where(ok_entry >= 0, at_entry, -1),
                    np.where(ok_exit >= 0, at_exit - 1, -1),
                    ends,
                ],
                axis=1,
            )
            ok = (j >= 0) & ((j < gs[:, None] - 1) | (j > e[:, None]))
            j = np.where(ok, j, 0)
            q = pid[j]
            same = q == source
            after_j = np.where(has_next[j], cat[nxt[j]], -1)
            add = d[cat[j], cat[entry][:, None]] + np.where(
                after_j >= 0, d[cat[exit_][:, None], np.maximum(after_j, 0)] - edge[j], 0
            )
            new_s = cost[source] + removed + np.where(same, add, -inner)
            new_q = np.where(same, new_s, cost[q] + add + inner)
            delta = np.where(ok, _square_delta(cost, s, new_s, q, new_q), _NONE)

            def relocation(a: int, j: np.ndarray = j, rev: bool = rev) -> _Move:
                row = a // j.shape[1]
                return ("or", int(gs[row]), int(e[row] - gs[row] + 1), int(j.flat[a]), rev)

            best.offer(delta, relocation)

    # tail exchange: orders s (cut after i) and q (cut after j) swap their tails
    i = mine
    c1, c2 = nb[cat[i]], nb[cat[nxt[i]]]
    p1 = gpos[np.maximum(c1, 0)]
    j = np.concatenate(
        [
            np.where((c1 >= 0) & (st.idx[p1] >= 1), p1 - 1, -1),  # a_j+1 near a_i
            np.where((c2 >= 0) & has_next[i][:, None], gpos[np.maximum(c2, 0)], -1),  # a_j ~ a_i+1
            np.broadcast_to(st.ends[None, :], (i.size, k)),  # q's end: s's tail goes there
        ],
        axis=1,
    )
    jj = np.maximum(j, 0)
    s, q = pid[i][:, None], pid[jj]
    ok = (j >= 0) & (q != s)
    ii = i[:, None]
    new_s = cum[ii] + np.where(has_next[jj], d[cat[ii], cat[nxt[jj]]] + cost[q] - cum[nxt[jj]], 0)
    new_q = cum[jj] + np.where(has_next[ii], d[cat[jj], cat[nxt[ii]]] + cost[s] - cum[nxt[ii]], 0)
    delta = np.where(ok, _square_delta(cost, s, new_s, q, new_q), _NONE)
    width = j.shape[1]
    best.offer(delta, lambda a: ("swap", int(i[a // width]), int(j.flat[a]), 0, False))
    # ... or s's tail, reversed, appended to q's end
    s, qs = pid[g][:, None], np.arange(k)[None, :]
    tail = cost[s] - cum[g + 1][:, None]
    new_q = cost[qs] + d[cat[st.ends[qs]], cat[st.ends[s]]] + tail
    new_s = np.broadcast_to(cum[g][:, None], new_q.shape)
    delta = np.where(qs != s, _square_delta(cost, s, new_s, qs, new_q), _NONE)
    best.offer(delta, lambda a: ("give", int(g[a // k]), int(a % k), 0, True))
    return best.gain, best.move


def _apply(st: _Orders, move: _Move) -> tuple[int, int]:
    """Carry out `move` (from `_best_move`) on the orders and refresh the tables; returns
    the two orders it changed (the same one twice for a move inside an order)."""
    kind, a, b, c, rev = move
    o, pid, idx = st.orders, st.pid, st.idx
    s = q = int(pid[a])
    if kind == "rev":  # positions a+1..b of one order
        x, y = idx[a], idx[b]
        o[s][x + 1 : y + 1] = o[s][x + 1 : y + 1][::-1].copy()
    elif kind == "or":  # segment at a of length b goes after position c
        q, x = int(pid[c]), idx[a]
        seg = o[s][x : x + b].copy()
        after = st.cat[c]
        o[s] = np.concatenate([o[s][:x], o[s][x + b :]])
        at = int(np.flatnonzero(o[q] == after)[0]) + 1
        o[q] = np.concatenate([o[q][:at], seg[::-1] if rev else seg, o[q][at:]])
    elif kind == "swap":  # tails after positions a and b
        q, x, y = int(pid[b]), idx[a], idx[b]
        ts, tq = o[s][x + 1 :].copy(), o[q][y + 1 :].copy()
        o[s] = np.concatenate([o[s][: x + 1], tq])
        o[q] = np.concatenate([o[q][: y + 1], ts])
    else:  # "give": the tail after position a, reversed, to the end of order b
        q, x = b, idx[a]
        tail = o[s][x + 1 :][::-1].copy()
        o[s] = o[s][: x + 1].copy()
        o[q] = np.concatenate([o[q], tail])
    st.refresh()
    return s, q


def _descend(
    st: _Orders,
    nb: np.ndarray,
    seg_max: int,
    dirty: np.ndarray,
    max_moves: int,
    on_move: Callable[[], None],
) -> int:
    """Local search on `st` in place until no order has an improving move or after
    `max_moves` moves: each order to look at (`dirty` (k,) bool, costliest first) makes its
    best move; an order is looked at again once a move touched it; with none left, one sweep
    over all orders finds what moves elsewhere opened up. `on_move` runs after each move
    (to keep the best plan seen). Returns the moves made."""
    moves, full = 0, bool(dirty.all())
    while moves < max_moves:
        if not dirty.any():
            if full:
                break
            dirty[:], full = True, True
            continue
        for s in np.argsort(-st.cost, kind="stable").tolist():
            if not dirty[s] or moves >= max_moves:
                continue
            dirty[s] = False
            _, move = _best_move(st, nb, seg_max, s)
            if move is None:
                continue
            dirty[list(_apply(st, move))], full, moves = True, False, moves + 1
            on_move()
    return moves


def _kick(st: _Orders, rng: np.random.Generator, seg_max: int) -> tuple[int, int] | None:
    """Perturbation of the iterated search, in place: a random segment (1..2 `seg_max`
    cells, never the start) of the costliest order moves, either way round, to its cheapest
    insertion place in one of the two other orders it would leave cheapest (drawn at
    random). Returns (source, receiver), or None when the costliest order has < 3 cells."""
    o, d = st.orders, st.d
    s = int(np.argmax(st.cost))
    n = len(o[s])
    if n < 3 or len(o) < 2:
        return None
    a = int(rng.integers(1, n))
    seg = o[s][a : a + int(rng.integers(1, 2 * seg_max + 1))].copy()
    inner = int(d[seg[:-1], seg[1:]].sum())
    options = []  # (receiver's new cost, receiver, insert after index, segment)
    for q in range(len(o)):
        if q == s:
            continue
        nxt = np.r_[o[q][1:], -1]
        after = np.maximum(nxt, 0)
        for sg in (seg, seg[::-1]):
            add = d[o[q], sg[0]] + np.where(nxt >= 0, d[sg[-1], after] - d[o[q], after], 0)
            j = int(np.argmin(add))
            options.append((int(st.cost[q]) + int(add[j]) + inner, q, j, sg))
    options.sort(key=lambda x: (x[0], x[1], x[2]))
    _, q, j, sg = options[int(rng.integers(min(2, len(options))))]
    o[s] = np.concatenate([o[s][:a], o[s][a + len(seg) :]])
    o[q] = np.concatenate([o[q][: j + 1], sg, o[q][j + 1 :]])
    st.refresh()
    return s, q


def improve_orders(
    orders: list[np.ndarray],
    d: np.ndarray,
    max_moves: int = 300,
    seg_max: int = 20,
    radius: int = 1,
    kicks: int = 0,
    seed: int = 0,
) -> list[np.ndarray]:
    """The local search of the module docstring on k `orders` (lists of cell ids into the
    distances d (N,N), together a partition of range(N), start cells first), then `kicks`
    rounds of the iterated search (`_kick` the best plan, descend from the touched orders,
    keep the result if its (longest, sum of squared) order costs are lower; `seed` draws
    the kicks). Returns the orders of the shortest longest walk seen (the input when
    nothing beats it)."""
    st = _Orders(orders, d)
    nb = neighbour_lists(d, radius)
    k = len(orders)
    start_cost = int(st.cost.max())

    def key() -> tuple[int, int]:
        return int(st.cost.max()), int((st.cost * st.cost).sum())

    best_key, best = key(), [o.copy() for o in st.orders]

    def keep() -> None:
        nonlocal best_key, best
        if key() < best_key:
            best_key, best = key(), [o.copy() for o in st.orders]

    _descend(st, nb, seg_max, np.ones(k, dtype=bool), max_moves, keep)
    rng = np.random.default_rng(seed)
    for _ in range(kicks):
        st.orders = [o.copy() for o in best]  # kick the best plan seen
        st.refresh()
        touched = _kick(st, rng, seg_max)
        if touched is None:
            break
        dirty = np.zeros(k, dtype=bool)
        dirty[list(touched)] = True
        keep()
        _descend(st, nb, seg_max, dirty, max_moves, keep)
    if best_key[0] >= start_cost:
        return [np.asarray(o, dtype=np.int64).copy() for o in orders]
    return best


def _greedy_cuts(
    approach: np.ndarray, cum: np.ndarray, first: int, m: int, limit: int
) -> list[tuple[int, int, int]] | None:
    """Cut positions first..first+m-1 of a doubled tour into segments that an agent each
    walks in at most `limit` steps (from its start to the nearer end of the segment, then
    along it): from the first position not cut yet, the unused agent that reaches farthest
    takes the next segment (ties: the one whose start is farthest from the stretch still
    to cut, so agents near it stay free; then the lowest index). approach (k, 2m): BFS
    steps from each agent's start to each position; cum (2m,): steps along the tour from
    position 0. Returns (agent, first position, last position) per segment, or None when
    the k agents do not suffice."""
    k = approach.shape[0]
    free = np.ones(k, dtype=bool)
    pos, end = first, first + m
    out = []
    while pos < end:
        ahead = approach[:, pos:end]
        cost = np.minimum(approach[:, pos : pos + 1], ahead) + (cum[pos:end] - cum[pos])
        ok = (cost <= limit) & free[:, None]
        can = ok.any(1)
        if not can.any():
            return None
        reach = np.where(can, ok.shape[1] - 1 - np.argmax(ok[:, ::-1], axis=1), -1)
        later = np.where(free, ahead.min(1), -1)
        i = int(np.lexsort((np.arange(k), -later, -reach))[0])
        out.append((i, pos, pos + int(reach[i])))
        free[i] = False
        pos += int(reach[i]) + 1
    return out


def split_tour(
    d: np.ndarray, starts: np.ndarray, tour: np.ndarray, rotations: int = 16
) -> list[np.ndarray]:
    """The tour-splitting plan (module docstring): k orders, order i = `starts`[i] then one
    contiguous stretch (or none) of the closed `tour` without the starts, walked from its
    nearer end. d (N,N): distances; starts (k,): distinct cell ids; tour (N,): every cell id
    once. The cuts come from a bisection on the longest order's cost, trying `rotations` evenly
    spaced first cuts (and the one after the tour's longest hop) with `_greedy_cuts` (a
    heuristic check: the smallest makespan it meets, not always the optimum).
    Deterministic; together the orders hold every cell once."""
    starts = np.asarray(starts, dtype=np.int64).ravel()
    tour = np.asarray(tour, dtype=np.int64).ravel()
    n, k = len(d), starts.size
    if k < 1:
        raise ValueError("split_tour needs at least one start")
    if not np.array_equal(np.sort(tour), np.arange(n)):
        raise ValueError(f"tour must hold each of the {n} cell ids once")
    if np.unique(starts).size != k or starts.min() < 0 or starts.max() >= n:
        raise ValueError(f"starts must be {k} distinct cell ids below {n}: {starts.tolist()}")
    is_start = np.zeros(n, dtype=bool)
    is_start[starts] = True
    rest = tour[~is_start[tour]]
    m = rest.size
    orders = [starts[i : i + 1].copy() for i in range(k)]
    if m == 0:
        return orders
    twice = np.r_[rest, rest]  # a stretch of the closed tour may wrap around
    cum = np.r_[0, np.cumsum(d[twice[:-1], twice[1:]])].astype(np.int64)
    approach = d[starts][:, twice].astype(np.int64)  # (k, 2m)
    hops = d[rest, np.roll(rest, -1)]
    firsts = sorted({int(x) for x in np.linspace(0, m, rotations, endpoint=False)}
                    | {(int(np.argmax(hops)) + 1) % m})  # fmt: skip

    def cut(limit: int) -> list[tuple[int, int, int]] | None:
        for f in firsts:
            found = _greedy_cuts(approach, cum, f, m, limit)
            if found is not None:
                return found
        return None

    hi = int(cum[m - 1] + approach[:, 0].min())  # one agent walks the tour from position 0
    best, lo = cut(hi), 0
    while lo < hi:
        mid = (lo + hi) // 2
        found = cut(mid)
        if found is None:
            lo = mid + 1
        else:
            hi, best = mid, found
    assert best is not None
    for i, a, b in best:
        seg = twice[a : b + 1]
        orders[i] = np.r_[starts[i], seg[::-1] if approach[i, b] < approach[i, a] else seg]
    return orders


def improve_team_paths(
    static: np.ndarray,
    paths: list[list[Cell]],
    max_moves: int = 300,
    seg_max: int = 20,
    radius: int = 1,
    max_cells: int = 4096,
    kicks: int = 0,
    seed: int = 0,
    split: bool = False,
) -> list[list[Cell]]:
    """Coverage `paths` (one per agent, 4-neighbour steps, together every free cell of
    `static` (H,W)) improved jointly (module docstring). Each returned path starts where
    its input path does and walks 4-neighbour steps; together they cover every cell the
    input covered; the longest is never longer than the input's. Maps of more than
    `max_cells` free cells are returned as they are (the N^2 distance table). split: also
    descend from the tour-splitting plan (`split_tour`) and keep the better plan before
    the kicks (module docstring; not when two paths start on one cell)."""
    static = np.asarray(static, dtype=bool)
    free = ~static
    if int(free.sum()) > max_cells or len(paths) < 1:
        return [list(p) for p in paths]
    w = static.shape[1]
    cells, d = free_cell_distances(free)
    local = np.full(static.size, -1, dtype=np.int64)
    local[cells] = np.arange(cells.size)
    # each cell goes to the path that reaches it soonest (ties: the lower agent)
    first = np.full(cells.size, np.iinfo(np.int64).max)
    owner = np.full(cells.size, -1, dtype=np.int64)
    flat_paths = []
    for a, path in enumerate(paths):
        ids = local[[r * w + c for r, c in path]]
        if (ids < 0).any():
            raise ValueError(f"path {a} steps on a static obstacle")
        uniq, at = np.unique(ids, return_index=True)
        sooner = at < first[uniq]
        first[uniq[sooner]], owner[uniq[sooner]] = at[sooner], a
        flat_paths.append(ids)
    if (owner < 0).any():
        return [list(p) for p in paths]  # not a coverage plan: nothing to improve
    orders = []
    for a, ids in enumerate(flat_paths):
        uniq, at = np.unique(ids, return_index=True)
        mine = owner[uniq] == a
        orders.append(ids[np.sort(at[mine])])
    before = max(len(p) - 1 for p in paths)
    if not split:
        better = improve_orders(orders, d, max_moves, seg_max, radius, kicks, seed)
    else:
        better = improve_orders(orders, d, max_moves, seg_max, radius)
        k = len(orders)
        starts = local[[r * w + c for r, c in (p[0] for p in paths)]]
        bound = makespan_lower_bound(cells.size, k)  # no plan is shorter
        if np.unique(starts).size == k and _plan_key(better, d)[0] > bound:
            tour = nearest_order(d, int(starts[0]))
            alt = improve_orders(split_tour(d, starts, tour), d, max_moves, seg_max, radius)
            if _plan_key(alt, d) < _plan_key(better, d):
                better = alt
        if kicks:
            better = improve_orders(better, d, max_moves, seg_max, radius, kicks, seed)
    out = [_walk(o, d, cells, w) for o in better]
    if max(len(p) - 1 for p in out) >= before:
        return [list(p) for p in paths]
    return out


def _plan_key(orders: list[np.ndarray], d: np.ndarray) -> tuple[int, int]:
    """(longest, sum of squared) walking costs of `orders` by the distances d."""
    cost = np.array([int(d[o[:-1], o[1:]].sum()) for o in orders], dtype=np.int64)
    return int(cost.max()), int((cost * cost).sum())


def _walk(order: np.ndarray, d: np.ndarray, cells: np.ndarray, width: int) -> list[Cell]:
    """The cells of `order` (local ids) joined by shortest paths: 4-neighbour steps."""
    index = {int(c): i for i, c in enumerate(cells)}
    out = [int(order[0])]
    for v in order[1:].tolist():
        u = out[-1]
        while d[u, v] > 1:
            r, c = divmod(int(cells[u]), width)
            for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
                x = index.get(nr * width + nc, -1) if nc >= 0 and nc < width else -1
                if x >= 0 and d[x, v] == d[u, v] - 1:
                    u = x
                    break
            out.append(u)
        out.append(v)
    return [divmod(int(cells[x]), width) for x in out]
