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

`CoverageMapper` (used when `EnvConfig.coverage_map` = G > 0): the whole grid around each
agent in G x G blocks of s x s cells, s the smallest odd size with G * s >= 2 * max(H, W) - 1
(so the map shows every cell from anywhere). Block (a, b) covers the cells at offsets
[(a - G//2) * s - s//2, (a - G//2) * s + s//2] (rows, likewise columns for b) from the agent;
its two values are the fraction of its s * s cells that are covered (V_tot >= 1, or K_i >= 1
with a finite range) and free (inside the grid and not a static obstacle). Computed from
summed-area tables: O(E H W) per step (O(E k H W) with a finite range).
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
                 comm_range: int) -> None:  # fmt: skip
        self.k, self.h, self.w, self.pad, self.range = n_agents, height, width, pad, comm_range
        self.shape = (height + 2 * pad, width + 2 * pad)
        # (E,k,H+2p,W+2p): zero padding, so a window reads 0 visits outside the grid
        self.maps = np.zeros((num_envs, n_agents, *self.shape), dtype=np.uint8)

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
        self.merge(np.asarray(idx), agent_pos)

    def visit(self, moved: np.ndarray, agent_pos: np.ndarray) -> None:
        """After a step's moves: moved (E,k) bool, agent_pos (E,k,2) the cells now held."""
        e_i, a_i = np.nonzero(moved)
        if e_i.size:
            p = self.pad
            r, c = agent_pos[e_i, a_i, 0] + p, agent_pos[e_i, a_i, 1] + p
            v = self.maps[e_i, a_i, r, c]
            self.maps[e_i, a_i, r, c] = v + (v < 255)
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
        flat = self.maps.reshape(-1, self.shape[0] * self.shape[1])
        merged = np.maximum.reduceat(flat[agent], starts, axis=0)
        flat[agent] = np.repeat(merged, np.diff(np.r_[starts, len(agent)]), axis=0)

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
    """The egocentric G x G coverage map (rules in the module docstring)."""

    def __init__(self, g: int, height: int, width: int) -> None:
        self.g, self.h, self.w = g, height, width
        s = -(-(2 * max(height, width) - 1) // g)
        self.block = s + 1 - s % 2  # odd
        s = self.block
        self.lo = (np.arange(g) - g // 2) * s - s // 2  # (G,) first offset of each block

    @staticmethod
    def table(x: np.ndarray) -> np.ndarray:
        """Summed-area table: (..., H, W) -> (..., H+1, W+1) int32, T[i, j] = x[:i, :j].sum()."""
        out = np.zeros((*x.shape[:-2], x.shape[-2] + 1, x.shape[-1] + 1), dtype=np.int32)
        np.cumsum(x, axis=-2, dtype=np.int32, out=out[..., 1:, 1:])
        np.cumsum(out[..., 1:, 1:], axis=-1, out=out[..., 1:, 1:])
        return out

    def fractions(self, table: np.ndarray, which: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Block sums / s^2: table (N,H+1,W+1), which (D,k) the table of each agent, pos
        (D,k,2) -> (D,k,G,G) float32."""
        s = self.block
        r0 = np.clip(pos[..., 0, None] + self.lo, 0, self.h)  # (D,k,G)
        r1 = np.clip(pos[..., 0, None] + self.lo + s, 0, self.h)
        c0 = np.clip(pos[..., 1, None] + self.lo, 0, self.w)
        c1 = np.clip(pos[..., 1, None] + self.lo + s, 0, self.w)
        t = which[..., None, None]
        a, b = r0[..., :, None], r1[..., :, None]
        c, d = c0[..., None, :], c1[..., None, :]
        total = table[t, b, d] - table[t, a, d] - table[t, b, c] + table[t, a, c]
        return (total / np.float32(s * s)).astype(np.float32)
