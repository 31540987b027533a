"""Stage 1 of the step: the dynamic obstacles' seeded random walk.

`ObstacleWalk` holds `CoverageCore`'s stage methods for the walk; it is a mixin, not a
component: it works on the core's state (declared below) and has no state of its own. It
lives apart from the core because the walk is its own rule with its own fast path: each
episode's choices for every step are hashed into a table when the episode starts
(`_walk_table`), and a step is m^2 position compares (obstacle j's target must be off every
obstacle as it stands when j moves). `dynamic_choices` is the same numbers read one step at
a time, the form the reference tests use.
"""

from __future__ import annotations

import numpy as np

from covermarl.env import observations as O
from covermarl.env import rng as hrng
from covermarl.env.config import EnvConfig
from covermarl.env.types import World


def dynamic_choices(keys: np.ndarray, t: np.ndarray, n_obstacles: int) -> np.ndarray:
    """(E,m) int in 0..4: each obstacle's random-walk choice at step t (4 = stay), a hash of
    the episode's obstacle key, t and the obstacle index (see `covermarl.env.rng`)."""
    j = np.arange(n_obstacles, dtype=np.uint64)
    u = hrng.hash_u64(keys[:, None], t[:, None], j[None, :])
    return (u % np.uint64(5)).astype(np.int64)


class ObstacleWalk:
    """`CoverageCore`'s obstacle-walk stage (see the module docstring)."""

    config: EnvConfig
    world: World
    _canvas: np.ndarray  # (cells, 3) uint8 padded canvas of every env
    _cell_rc: np.ndarray  # (H*W, 2) (row, col) of each plain cell
    _delta_byte: np.ndarray  # (5,) canvas byte offset per action
    _delta_plain: np.ndarray  # (5,) plain offset per action
    _dyn_byte: np.ndarray  # (E,m) canvas OCC byte of each obstacle
    _dyn_plain: np.ndarray  # (E,m) plain cell of each obstacle
    _plain_base_m: np.ndarray  # (E,m) plain index of each env's (0, 0)
    _obstacle_hash: np.ndarray  # (m,) uint64
    _step_hash: np.ndarray  # (T+1,) uint64
    _walk: np.ndarray  # (T+1,E,m) int8 choices
    _walk_at: np.ndarray  # (E,m) e*m + j
    _walk_cur: np.ndarray  # (E,m) this step's entries of `_walk`

    def move_dynamic_obstacles(self, running: np.ndarray, all_running: bool = True) -> None:
        """Stage 1: dynamic obstacles take their seeded random-walk step, in index order."""
        w = self.world
        m = w.dyn_pos.shape[1]
        if m == 0:
            return
        choice = self._walk.reshape(-1)[self._walk_cur]  # (E,m) in 0..4, 4 = stay
        old = self._dyn_byte  # (E,m)
        new = old + np.take(self._delta_byte, choice)
        cf = self._canvas.reshape(-1)  # flat canvas: cell c, channel ch at 3c + ch
        # no static obstacle and no agent there (agents do not move during this stage)
        ok = (cf[new + (O.STATIC - O.OCC)] == 0) & (cf[new] != O.AGENT)
        if not all_running:
            ok &= running[:, None]
        # In index order, obstacle j needs its target off every obstacle as it stands then:
        # the earlier ones where they went, itself and the later ones where they were (so
        # staying, new == old, never counts as a move). m^2 comparisons, no canvas writes.
        now = old.copy()  # (E,m) cells as the walk proceeds
        for j in range(m):
            okj, nj = ok[:, j], new[:, j]  # views: `ok` ends as the moves that happen
            for i in range(m):
                okj &= nj != now[:, i]
            now[:, j] = np.where(okj, nj, now[:, j])
        cf[old] = 0
        cf[now] = O.DYNAMIC  # after the clears: a vacated cell may be re-entered
        old[...] = now
        plain_step = np.take(self._delta_plain, choice)
        plain_step *= ok
        self._dyn_plain += plain_step
        w.dyn_pos[...] = np.take(self._cell_rc, self._dyn_plain - self._plain_base_m, axis=0)

    def _set_walk_cursor(self, sel: slice | np.ndarray) -> None:
        """Point the envs `sel` at their walk-table entries of step t (<= max_steps)."""
        t = np.minimum(self.world.t[sel], self.config.max_steps)[:, None]
        self._walk_cur[sel] = self._walk_at[sel] + t * self._walk_at.size

    def _walk_table(self, keys: np.ndarray) -> np.ndarray:
        """`dynamic_choices(keys, t, m)` for t = 0..max_steps, with the counter hashes looked
        up (the same numbers, two mixing rounds instead of four): keys (D,) -> (D, (T+1)*m)
        int8, entry t*m + j. Hashed in blocks of envs whose temporaries stay small: fresh
        megabytes would cost more in page faults than the hashing."""
        m, steps = len(self._obstacle_hash), len(self._step_hash)
        out = np.empty((len(keys), steps * m), dtype=np.int8)
        per = max(1, 8192 // (steps * m))  # envs per block
        pattern = np.tile(self._obstacle_hash, per * steps)
        five = np.uint64(5)
        for b0 in range(0, len(keys), per):
            kb = keys[b0 : b0 + per]
            h = hrng.splitmix64(kb[:, None] ^ self._step_hash[None, :])  # (B,T+1)
            u = np.repeat(h.reshape(-1), m)  # (B*(T+1)*m,)
            u ^= pattern[: u.size]
            u = hrng.splitmix64(u)
            u -= u // five * five  # u % 5: NumPy divides by a scalar fast, not mods
            out[b0 : b0 + per] = u.reshape(len(kb), -1)
        return out
