"""Optional observation parts for large maps: a communication range and a coverage map.

`TeamKnowledge` (used when `EnvConfig.comm_range` is an integer r): each agent i keeps its
own visit map K_i, the counts its ETR window shows in place of the team's V_tot.

- reset: K_i is 1 on agent i's start cell and 0 elsewhere; then a merge.
- every step, after the visit update: an agent that moved adds 1 (saturating at 255) to
  K_i at the cell it entered; then a merge.
- merge: agents i and j are linked when their Chebyshev distance max(|dr|, |dc|) <= r; in
  every connected component of the links (relaying through teammates), every member's map
  becomes the cell-wise maximum of the members' maps. Every agent relays, including one
  whose battery is empty.

So K_i > 0 exactly on the cells visited by agents whose information reached i through a
chain of contacts, and K_i <= min(V_tot, 255). When all agents are always linked (r >= the
grid's larger side - 1) K_i = min(V_tot, 255), the paper's shared channel: a cell gains at
most one visit per step, so the maximum of the maps is the count. Two agents that visited a
cell while apart count it once after they meet (the maps are merged, not added).

Memory: K is (E, k, H+2p, W+2p) uint8 (p = window // 2), kept only with a finite range; a
merge gathers the maps of the agents in components of two or more once per step.

`CoverageMapper` (used when `EnvConfig.coverage_map` = G > 0): a minimap of the whole grid.
The grid is cut into b x b blocks from its top-left corner, b = ceil(max(H, W) / (G//2 + 1))
(so at most G//2 + 1 blocks per side), and each agent sees the G x G blocks centred on the
block holding it: egocentric at block resolution, every cell in view from anywhere. A
block's two values are the fraction of its b * b cells that are covered (V_tot >= 1, or
K_i >= 1 with a finite range) and free (in the grid, not a static obstacle); blocks beyond
the grid read 0. Block counts are kept up to date incrementally (a newly covered cell adds
1; a merge recounts the merged map once per component), so the map costs O(E k G^2) per step
without a range.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import as_strided


def components(pos: np.ndarray, comm_range: int) -> tuple[np.ndarray, np.ndarray]:
    """Connected components of the range graph. pos (D,k,2) -> label (D,k) (the smallest
    agent index of the component) and size (D,k) (members of the agent's component)."""
    d = np.abs(pos[:, :, None, :] - pos[:, None, :, :]).max(-1)  # (D,k,k) Chebyshev
    reach = (d <= comm_range).astype(np.float32)  # includes i -> i
    # transitive closure by repeated squaring: at most log2(k) products
    while True:
        grown = (reach @ reach > 0).astype(np.float32)
        if np.array_equal(grown, reach):
            break
        reach = grown
    linked = reach > 0
    return linked.argmax(-1), linked.sum(-1)


class TeamKnowledge:
    """Per-agent visit maps merged on contact (rules in the module docstring)."""

    def __init__(self, num_envs: int, n_agents: int, height: int, width: int, pad: int,
                 comm_range: int, mapper: CoverageMapper | None = None) -> None:  # fmt: skip
        self.k, self.h, self.w, self.pad, self.range = n_agents, height, width, pad, comm_range
        self.shape = (height + 2 * pad, width + 2 * pad)
        # (E,k,H+2p,W+2p): zero padding, so a window reads 0 visits outside the grid
        self.maps = np.zeros((num_envs, n_agents, *self.shape), dtype=np.uint8)
        # with a coverage map: known cells per block of `mapper`, (E,k,rows,cols)
        self.mapper = mapper
        blocks = (0, 0) if mapper is None else mapper.padded
        self.counts = np.zeros((num_envs, n_agents, *blocks), dtype=np.int32)

    def recount(self, idx: np.ndarray | slice) -> None:
        """Recompute the block counts of the envs idx from their maps."""
        if self.mapper is not None:
            known = self.grid()[idx] > 0
            n = known.shape[0] * self.k
            counts = self.mapper.block_counts(known.reshape(n, self.h, self.w))
            self.counts[idx] = counts.reshape(-1, self.k, *counts.shape[1:])

    def grid(self) -> np.ndarray:
        """(E,k,H,W) view of the maps without padding."""
        p = self.pad
        return self.maps[:, :, p : p + self.h, p : p + self.w]

    def reset(self, idx: np.ndarray, agent_pos: np.ndarray) -> None:
        """New episodes of the envs idx (D,): each agent knows its start cell (D,k,2)."""
        p = self.pad
        self.maps[idx] = 0
        e = np.asarray(idx)[:, None]
        self.maps[e, np.arange(self.k), agent_pos[..., 0] + p, agent_pos[..., 1] + p] = 1
        self.recount(idx)
        self.merge(np.asarray(idx), agent_pos)

    def visit(self, moved: np.ndarray, agent_pos: np.ndarray) -> None:
        """After a step's moves: moved (E,k) bool, agent_pos (E,k,2) the cells now held."""
        e_i, a_i = np.nonzero(moved)
        if e_i.size:
            p = self.pad
            r, c = agent_pos[e_i, a_i, 0] + p, agent_pos[e_i, a_i, 1] + p
            v = self.maps[e_i, a_i, r, c]
            self.maps[e_i, a_i, r, c] = v + (v < 255)
            if self.mapper is not None:  # a newly known cell adds one to its block
                new = v == 0
                cells = np.stack([r[new] - p, c[new] - p], axis=-1)
                self.mapper.add(self.counts, (e_i[new], a_i[new]), cells)
        self.merge(np.arange(len(agent_pos)), agent_pos)

    def merge(self, idx: np.ndarray, agent_pos: np.ndarray) -> None:
        """Merge the maps within each component, for the envs idx (D,) at agent_pos (D,k,2)."""
        if self.k == 1:
            return
        label, size = components(agent_pos, self.range)
        shared = size > 1
        if not shared.any():
            return
        rows = np.broadcast_to(idx[:, None], label.shape)[shared]
        group = rows * self.k + label[shared]  # one id per (env, component)
        agent = (rows * self.k + np.nonzero(shared)[1]).astype(np.int64)
        order = np.argsort(group, kind="stable")
        group, agent = group[order], agent[order]
        starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
        sizes = np.diff(np.r_[starts, len(agent)])
        flat = self.maps.reshape(-1, self.shape[0] * self.shape[1])
        # the j-th members of all components at once (ufunc.reduceat over rows of maps is
        # ~20x slower than these gathers)
        merged = flat[agent[starts]]
        for j in range(1, int(sizes.max())):
            has = np.flatnonzero(sizes > j)
            if has.size == len(starts):
                np.maximum(merged, flat[agent[starts + j]], out=merged)
            else:
                merged[has] = np.maximum(merged[has], flat[agent[starts[has] + j]])
        flat[agent] = np.repeat(merged, sizes, axis=0)
        if self.mapper is not None:
            p = self.pad
            known = merged.reshape(-1, *self.shape)[:, p : p + self.h, p : p + self.w] > 0
            per_agent = self.counts.reshape(-1, *self.counts.shape[2:])
            per_agent[agent] = np.repeat(self.mapper.block_counts(known), sizes, axis=0)

    def windows(self, idx: np.ndarray | slice, agent_pos: np.ndarray, z: int) -> np.ndarray:
        """(D,k,z,z) each agent's own map around it (envs idx, agent_pos (D,k,2))."""
        hp, wp = self.shape
        env = np.arange(len(self.maps))[idx]
        start = ((env[:, None] * self.k + np.arange(self.k)) * hp + agent_pos[..., 0]) * wp
        start += agent_pos[..., 1]  # window top-left = the agent's cell shifted by -p, +p
        n = self.maps.size - (z - 1) * (wp + 1)
        view = as_strided(self.maps.reshape(-1), shape=(n, z, z), strides=(1, wp, 1),
                          writeable=False)  # fmt: skip
        return view[start]


class CoverageMapper:
    """The egocentric G x G coverage minimap (rules in the module docstring). Block counts
    are kept with G//2 blocks of zeros around the grid's blocks, so an agent's G x G view
    is one gather at fixed offsets from its block."""

    def __init__(self, g: int, height: int, width: int) -> None:
        self.g, self.h, self.w, self.half = g, height, width, g // 2
        self.block = -(-max(height, width) // (self.half + 1))
        self.rows, self.cols = -(-height // self.block), -(-width // self.block)
        self.padded = (self.rows + 2 * self.half, self.cols + 2 * self.half)
        a = np.arange(g)
        self.offsets = a[:, None] * self.padded[1] + a[None, :]  # (G,G) from the view's corner
        self.scale = np.float32(1.0 / (self.block * self.block))

    def block_counts(self, x: np.ndarray) -> np.ndarray:
        """(N,H,W) bool -> (N, rows + 2h, cols + 2h) int32: true cells per block, h = G//2
        blocks of zeros around."""
        b, n, h = self.block, x.shape[0], self.half
        if self.rows * b != self.h or self.cols * b != self.w:
            padded = np.zeros((n, self.rows * b, self.cols * b), dtype=bool)
            padded[:, : self.h, : self.w] = x
            x = padded
        out = np.zeros((n, *self.padded), dtype=np.int32)
        inner = out[:, h : h + self.rows, h : h + self.cols]
        x.reshape(n, self.rows, b, self.cols, b).sum((2, 4), dtype=np.int32, out=inner)
        return out

    def add(self, counts: np.ndarray, index: tuple[np.ndarray, ...], pos: np.ndarray) -> None:
        """One more true cell at each pos (n,2) of counts[index] (index: leading axes)."""
        br = pos[:, 0] // self.block + self.half
        bc = pos[:, 1] // self.block + self.half
        np.add.at(counts, (*index, br, bc), 1)

    def crop(self, counts: np.ndarray, which: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """counts (N, rows + 2h, cols + 2h), which (D,k) the counts of each agent, pos (D,k,2)
        -> (D,k,G,G) float32 fractions of the blocks centred on each agent's block."""
        rp, cp = self.padded
        base = which * (rp * cp) + (pos[..., 0] // self.block) * cp + pos[..., 1] // self.block
        got = np.take(counts.reshape(-1), base[..., None, None] + self.offsets)
        return got.astype(np.float32) * self.scale
