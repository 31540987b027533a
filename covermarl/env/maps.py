"""Map generation for a batch of D envs: static obstacles, agent and obstacle starts.

Every generated map has exactly one 4-connected free region, so 100% coverage is reachable.
Generation is a pure function of each env's key and episode number (`covermarl.env.rng`).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from covermarl.env import rng as hrng
from covermarl.env.config import EnvConfig

_MAX_TRIES = 200
# 4-neighbourhood inside each map, never across the batch axis
_PLANAR = np.zeros((3, 3, 3), dtype=bool)
_PLANAR[1] = ndimage.generate_binary_structure(2, 1)


class MapGenerationError(RuntimeError):
    """No connected map could be generated for the configuration."""


def layout_to_grid(layout: tuple[str, ...]) -> np.ndarray:
    """Rows of `#`/`.` -> (H, W) bool array, True = static obstacle."""
    return np.array([[c == "#" for c in row] for row in layout], dtype=bool)


def grid_to_layout(static: np.ndarray) -> tuple[str, ...]:
    """(H, W) bool obstacle grid -> rows of `#`/`.`."""
    return tuple("".join("#" if v else "." for v in row) for row in static)


def connected(static: np.ndarray) -> np.ndarray:
    """(D,H,W) bool obstacles -> (D,) bool: free cells form exactly one 4-connected region."""
    labels, _ = ndimage.label(~static, structure=_PLANAR)
    flat = labels.reshape(labels.shape[0], -1)
    # labels are numbered in scan order, so each map's labels are one contiguous range
    hi = flat.max(1)
    lo = np.where(flat > 0, flat, np.iinfo(flat.dtype).max).min(1)
    return (hi > 0) & (hi == lo)


def _scatter(h: int, w: int, n: int, keys: np.ndarray, eps: np.ndarray, a: int) -> np.ndarray:
    """(D,H,W): the n cells of lowest hash priority become obstacles."""
    cells = np.arange(h * w)
    prio = hrng.hash_u64(keys[:, None], eps[:, None], hrng.MAP, a, cells[None, :])
    static = np.zeros((len(keys), h * w), dtype=bool)
    if n:
        # hashes of distinct cells are distinct (splitmix64 is a bijection), so the n
        # smallest are a well-defined set and a partial sort finds it
        idx = np.argpartition(prio, n - 1, axis=1)[:, :n] if n < h * w else cells[None, :]
        np.put_along_axis(static, idx, True, axis=1)
    return static.reshape(-1, h, w)


def _warehouse(h: int, w: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """(H,W): shelf segments (length 2-4) along every third row, cross-aisles between."""
    static = np.zeros((h, w), dtype=bool)
    segments: list[tuple[int, int, int]] = []
    for r in range(1, h - 1, 3):
        c = 1 + int(rng.integers(0, 2))
        while c < w - 1:
            end = min(c + int(rng.integers(2, 5)), w - 1)
            segments.append((r, c, end))
            c = end + 1 + int(rng.integers(1, 3))
    placed = 0
    for i in rng.permutation(len(segments)):
        r, c0, c1 = segments[int(i)]
        take = min(c1 - c0, n - placed)
        static[r, c0 : c0 + take] = True
        placed += take
        if placed == n:
            break
    if placed < n:  # shelves full (or none fit): scatter the rest on aisle cells
        free = np.flatnonzero(~static.ravel())
        static.ravel()[rng.choice(free, size=n - placed, replace=False)] = True
    return static


def generate_static(config: EnvConfig, keys: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """(D,H,W) bool static obstacles for envs with keys (D,) uint64 at episodes eps (D,).

    A fixed `layout` is broadcast (after checking it is connected); generators retry with a
    new attempt counter until the free region is connected.
    """
    d = len(keys)
    if config.layout is not None:
        static = layout_to_grid(config.layout)
        if not connected(static[None])[0]:
            raise MapGenerationError("layout's free cells are not one connected region")
        return np.broadcast_to(static, (d, *static.shape)).copy()
    h, w, n = config.height, config.width, config.n_static_obstacles
    out = np.zeros((d, h, w), dtype=bool)
    todo = np.arange(d)
    for attempt in range(_MAX_TRIES):
        if config.map_generator == "warehouse":
            seeds = hrng.hash_u64(keys[todo], eps[todo], hrng.MAP, attempt)
            cand = np.stack([_warehouse(h, w, n, np.random.default_rng(int(s))) for s in seeds])
        else:
            cand = _scatter(h, w, n, keys[todo], eps[todo], attempt)
        ok = connected(cand)
        out[todo[ok]] = cand[ok]
        todo = todo[~ok]
        if todo.size == 0:
            return out
    raise MapGenerationError(
        f"no connected {h}x{w} map with {n} {config.map_generator} obstacles in {_MAX_TRIES} tries"
    )


def smallest(prio: np.ndarray, n: int) -> np.ndarray:
    """(D,N) -> (D,n) column indices of the n smallest entries per row, in ascending order
    (ties by index, as a stable argsort; a partial sort first, since n << N)."""
    d, size = prio.shape
    if n == 0:
        return np.zeros((d, 0), dtype=np.int64)
    if n >= size:
        return np.argsort(prio, axis=1, kind="stable")[:, :n]
    part = np.argpartition(prio, n - 1, axis=1)[:, :n]
    # a value tied with the n-th smallest may sit outside `part`: the stable order then
    # needs the full sort (starts use 53-bit uniforms, so ties are vanishingly rare)
    kth = np.take_along_axis(prio, part, axis=1).max(1, keepdims=True)
    if (np.count_nonzero(prio == kth, axis=1) > 1).any():
        return np.argsort(prio, axis=1, kind="stable")[:, :n]
    vals = np.take_along_axis(prio, part, axis=1)
    order = np.lexsort((part, vals), axis=1)
    return np.take_along_axis(part, order, axis=1)


def sample_starts(
    config: EnvConfig, static: np.ndarray, keys: np.ndarray, eps: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Agent starts (D,k,2) and dynamic-obstacle starts (D,m,2) on distinct free cells.

    Fixed `agent_starts` / `dynamic_starts` are used as given (and their cells excluded from
    the random draws); the rest are the free cells of lowest hash priority.
    """
    d, h, w = static.shape
    k, m = config.n_agents, config.n_dynamic_obstacles
    cells = np.arange(h * w)
    rows = np.arange(d)[:, None]
    prio = hrng.hash_uniform(keys[:, None], eps[:, None], hrng.STARTS, cells[None, :])
    prio[static.reshape(d, -1)] = np.inf
    fixed_agents = fixed_dyn = None
    if config.agent_starts is not None:
        fixed_agents = np.broadcast_to(np.array(config.agent_starts, np.int64), (d, k, 2)).copy()
        if static[rows, fixed_agents[..., 0], fixed_agents[..., 1]].any():
            raise MapGenerationError("an agent start lies on a static obstacle")
        np.put_along_axis(prio, fixed_agents[..., 0] * w + fixed_agents[..., 1], np.inf, axis=1)
    if config.dynamic_starts is not None:
        dyn_cells = np.array(config.dynamic_starts, np.int64).reshape(m, 2)
        fixed_dyn = np.broadcast_to(dyn_cells, (d, m, 2)).copy()
        if static[rows, fixed_dyn[..., 0], fixed_dyn[..., 1]].any():
            raise MapGenerationError("a dynamic obstacle start lies on a static obstacle")
        np.put_along_axis(prio, fixed_dyn[..., 0] * w + fixed_dyn[..., 1], np.inf, axis=1)
    n_agents = 0 if fixed_agents is not None else k
    n_dyn = 0 if fixed_dyn is not None else m
    picks = smallest(prio, n_agents + n_dyn)
    if not np.isfinite(np.take_along_axis(prio, picks, axis=1)).all():
        raise MapGenerationError(f"{k} agents + {m} obstacles exceed the free cells")
    agents = fixed_agents
    if agents is None:
        agents = np.stack(np.divmod(picks[:, :k], w), axis=-1).astype(np.int64)
    dyn = fixed_dyn
    if dyn is None:
        dyn_flat = picks[:, n_agents:]
        dyn = np.stack(np.divmod(dyn_flat, w), axis=-1).astype(np.int64).reshape(d, m, 2)
    return agents, dyn
