"""Preallocated ring storage for replay, one time step of all E envs per row.

`Storage` only keeps data; which rows get sampled is the samplers' business (TorchRL's split of
storage and sampler). Each key of the spec owns a NumPy array of shape
``(capacity_steps, E, *shape)``; row ``t`` holds one time step of every env, so a row index
``t`` and an env index ``e`` name one transition, and consecutive rows of one env column form
that env's stream (what the sequence sampler cuts windows from).

Ring order: rows are written ``0, 1, ..., capacity_steps - 1, 0, 1, ...``. Until the ring is full
the filled rows are exactly ``[0, steps_filled)``; once full every row is filled and the oldest
row is the one at ``cursor`` (the next to be overwritten).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from numpy.typing import DTypeLike

__all__ = ["Spec", "Storage"]

Spec = tuple[tuple[int, ...], DTypeLike]
"""One key's spec: the per-env item shape (without the E axis) and its dtype."""


def check_rng(rng: object) -> np.random.Generator:
    """Return ``rng`` if it is a ``np.random.Generator``, else raise TypeError."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def check_positive_int(value: object, name: str, *, minimum: int = 1) -> int:
    """Return ``value`` as int if it is an integer ``>= minimum``, else raise Type/ValueError."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def as_index_array(values: object, name: str) -> np.ndarray:
    """Convert ``values`` to an int64 array, raising TypeError for non-integer input."""
    arr = np.asarray(values)
    if arr.dtype.kind not in "iu":
        raise TypeError(f"{name} must be an integer array, got dtype {arr.dtype}")
    return arr.astype(np.int64, copy=False)


class Storage:
    """Preallocated ring of time steps for ``num_envs`` parallel envs.

    Args:
        specs: ``{key: (shape, dtype)}``; ``shape`` is one env's item shape (``()`` for a
            scalar per env), ``dtype`` anything ``np.dtype`` accepts. Compact dtypes (uint8
            grids, bool masks) are the caller's choice and are kept as given.
        capacity_steps: number of rows (time steps) in the ring, ``>= 1``.
        num_envs: E, the number of envs written per row, ``>= 1``.

    Arrays: ``data[key]`` has shape ``(capacity_steps, E, *shape)``. The storage holds
    ``capacity_steps * E`` transitions at most.
    """

    def __init__(self, specs: Mapping[str, Spec], capacity_steps: int, num_envs: int) -> None:
        self._capacity = check_positive_int(capacity_steps, "capacity_steps")
        self._num_envs = check_positive_int(num_envs, "num_envs")
        if not isinstance(specs, Mapping) or len(specs) == 0:
            raise ValueError("specs must be a non-empty mapping {key: (shape, dtype)}")
        self._specs: dict[str, tuple[tuple[int, ...], np.dtype[Any]]] = {}
        for key, spec in specs.items():
            if not isinstance(key, str):
                raise TypeError(f"spec keys must be str, got {key!r}")
            self._specs[key] = _parse_spec(key, spec)
        self._data: dict[str, np.ndarray] = {
            key: np.zeros((self._capacity, self._num_envs, *shape), dtype=dtype)
            for key, (shape, dtype) in self._specs.items()
        }
        self._cursor = 0  # next row to write
        self._steps_filled = 0  # rows holding data, <= capacity
        self._steps_added = 0  # monotone count of add() calls; samplers sync on it

    # ------------------------------------------------------------------ properties
    @property
    def specs(self) -> dict[str, tuple[tuple[int, ...], np.dtype[Any]]]:
        """The parsed specs ``{key: (shape, np.dtype)}`` (a copy)."""
        return dict(self._specs)

    @property
    def capacity_steps(self) -> int:
        """Number of rows (time steps) in the ring."""
        return self._capacity

    @property
    def num_envs(self) -> int:
        """E, the number of envs per row."""
        return self._num_envs

    @property
    def capacity(self) -> int:
        """Maximum number of stored transitions, ``capacity_steps * E``."""
        return self._capacity * self._num_envs

    @property
    def cursor(self) -> int:
        """The row the next ``add`` writes (the oldest row once the ring is full)."""
        return self._cursor

    @property
    def steps_filled(self) -> int:
        """Number of rows holding data, ``min(steps_added, capacity_steps)``."""
        return self._steps_filled

    @property
    def steps_added(self) -> int:
        """Total number of ``add`` calls since construction (never wraps)."""
        return self._steps_added

    @property
    def full(self) -> bool:
        """True once every row holds data (further adds overwrite the oldest row)."""
        return self._steps_filled == self._capacity

    @property
    def oldest(self) -> int:
        """Row index of the oldest stored step (0 until the ring is full, then ``cursor``)."""
        return self._cursor if self.full else 0

    @property
    def nbytes(self) -> int:
        """Total preallocated bytes of all arrays (for the run log)."""
        return int(sum(arr.nbytes for arr in self._data.values()))

    @property
    def data(self) -> dict[str, np.ndarray]:
        """The live ring arrays ``{key: (capacity_steps, E, *shape)}``; read them, do not write."""
        return dict(self._data)

    def __len__(self) -> int:
        """Number of stored transitions, ``steps_filled * E``."""
        return self._steps_filled * self._num_envs

    def valid_rows(self) -> np.ndarray:
        """Row indices holding data, oldest first: ``(steps_filled,) int64``.

        Before the ring is full this is ``0 .. steps_filled - 1``; afterwards it starts at
        ``cursor`` and wraps around.
        """
        return (self.oldest + np.arange(self._steps_filled, dtype=np.int64)) % self._capacity

    # ------------------------------------------------------------------ writing
    def add(self, step: Mapping[str, object]) -> None:
        """Write one time step of all E envs at row ``cursor`` and advance the cursor.

        Args:
            step: ``{key: array (E, *shape)}`` with exactly the spec's keys. A value's dtype
                must cast to the spec dtype under NumPy's ``same_kind`` rule, or be integer
                into integer (so int64 -> uint8 and float64 -> float32 are accepted; float ->
                int and int -> bool are not, they would hide a bug).

        Raises:
            ValueError: missing or unknown keys, or a value of the wrong shape (names the key).
            TypeError: a value whose dtype does not cast to the spec dtype (names the key).
        """
        if not isinstance(step, Mapping):
            raise TypeError(f"step must be a mapping of arrays, got {type(step).__name__}")
        missing = self._specs.keys() - step.keys()
        unknown = step.keys() - self._specs.keys()
        if missing or unknown:
            raise ValueError(
                f"step keys do not match the storage spec: missing {sorted(missing)}, "
                f"unknown {sorted(map(str, unknown))}"
            )
        # Validate everything first so a bad key never leaves a half-written row.
        values: dict[str, np.ndarray] = {}
        for key, (shape, dtype) in self._specs.items():
            value = np.asarray(step[key])
            expected = (self._num_envs, *shape)
            if value.shape != expected:
                raise ValueError(f"step[{key!r}] has shape {value.shape}, expected {expected}")
            if not _castable(value.dtype, dtype):
                raise TypeError(
                    f"step[{key!r}] has dtype {value.dtype}, which does not cast to the "
                    f"spec dtype {dtype} (same_kind rule, or integer to integer)"
                )
            values[key] = value
        row = self._cursor
        for key, value in values.items():
            self._data[key][row] = value
        self._cursor = (row + 1) % self._capacity
        self._steps_filled = min(self._steps_filled + 1, self._capacity)
        self._steps_added += 1

    # ------------------------------------------------------------------ reading
    def gather(
        self, t_idx: object, e_idx: object, keys: Iterable[str] | None = None
    ) -> dict[str, np.ndarray]:
        """Fancy-index stored items.

        Args:
            t_idx: integer row indices, e.g. ``(B,)`` or ``(B, L)`` for sequence windows.
            e_idx: integer env indices, broadcastable against ``t_idx`` (``(B,)`` with a
                ``(B, L)`` ``t_idx`` is broadcast as ``(B, 1)``).
            keys: which keys to gather (default: all).

        Returns:
            ``{key: array (*batch_shape, *shape)}`` (copies, spec dtype).

        Raises:
            TypeError: non-integer indices.
            ValueError: indices out of range or pointing at rows that hold no data yet.
        """
        t = as_index_array(t_idx, "t_idx")
        e = as_index_array(e_idx, "e_idx")
        if t.ndim == 2 and e.ndim == 1 and e.shape[0] == t.shape[0]:
            e = e[:, None]  # one env per window
        try:
            t, e = np.broadcast_arrays(t, e)
        except ValueError as err:
            raise ValueError(
                f"t_idx shape {t.shape} and e_idx shape {e.shape} do not broadcast"
            ) from err
        if t.size and (t.min() < 0 or t.max() >= self._steps_filled):
            raise ValueError(
                f"t_idx must lie in [0, steps_filled={self._steps_filled}), got range "
                f"[{t.min()}, {t.max()}]"
            )
        if e.size and (e.min() < 0 or e.max() >= self._num_envs):
            raise ValueError(
                f"e_idx must lie in [0, num_envs={self._num_envs}), got range "
                f"[{e.min()}, {e.max()}]"
            )
        names = list(self._specs) if keys is None else list(keys)
        for key in names:
            if key not in self._data:
                raise ValueError(f"unknown key {key!r}; storage keys are {sorted(self._data)}")
        return {key: self._data[key][t, e] for key in names}

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to restore the storage: specs, counters and array copies."""
        return {
            "specs": {k: (shape, dtype.str) for k, (shape, dtype) in self._specs.items()},
            "capacity_steps": self._capacity,
            "num_envs": self._num_envs,
            "cursor": self._cursor,
            "steps_filled": self._steps_filled,
            "steps_added": self._steps_added,
            "data": {k: v.copy() for k, v in self._data.items()},
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a ``state_dict()`` into this storage (same specs and sizes required).

        Raises:
            ValueError: a spec, size, counter or array that does not match this storage.
        """
        for name in ("specs", "capacity_steps", "num_envs", "cursor", "steps_filled", "data"):
            if name not in state:
                raise ValueError(f"storage state is missing {name!r}")
        specs = {k: _parse_spec(k, v) for k, v in state["specs"].items()}
        if specs != self._specs:
            raise ValueError(
                f"storage state specs {specs} differ from this storage's {self._specs}"
            )
        if state["capacity_steps"] != self._capacity or state["num_envs"] != self._num_envs:
            raise ValueError(
                f"storage state has capacity_steps={state['capacity_steps']}, "
                f"num_envs={state['num_envs']}; this storage has {self._capacity}, "
                f"{self._num_envs}"
            )
        cursor, filled = int(state["cursor"]), int(state["steps_filled"])
        added = int(state.get("steps_added", filled))
        if not (0 <= filled <= self._capacity) or filled != min(added, self._capacity):
            raise ValueError(f"inconsistent counters: steps_filled={filled}, steps_added={added}")
        if cursor != added % self._capacity:
            raise ValueError(f"inconsistent counters: cursor={cursor}, steps_added={added}")
        data = state["data"]
        if set(data) != set(self._data):
            raise ValueError(f"storage state data keys {sorted(data)} differ from the specs")
        for key, arr in data.items():
            arr = np.asarray(arr)
            own = self._data[key]
            if arr.shape != own.shape or arr.dtype != own.dtype:
                raise ValueError(
                    f"storage state data[{key!r}] is {arr.shape} {arr.dtype}, "
                    f"expected {own.shape} {own.dtype}"
                )
        for key, arr in data.items():
            np.copyto(self._data[key], arr)
        self._cursor, self._steps_filled, self._steps_added = cursor, filled, added


def _castable(src: np.dtype[Any], dst: np.dtype[Any]) -> bool:
    """Whether ``add`` accepts a value of dtype ``src`` for a spec of dtype ``dst``."""
    both_int = src.kind in "iu" and dst.kind in "iu"
    return both_int or bool(np.can_cast(src, dst, casting="same_kind"))


def _parse_spec(key: str, spec: object) -> tuple[tuple[int, ...], np.dtype[Any]]:
    """Validate one ``(shape, dtype)`` spec entry, naming ``key`` in any error."""
    if not isinstance(spec, tuple | list) or len(spec) != 2:
        raise TypeError(f"spec for {key!r} must be a (shape, dtype) pair, got {spec!r}")
    shape, dtype = spec
    if not isinstance(shape, tuple | list) or not all(
        isinstance(d, int | np.integer) and not isinstance(d, bool) and d >= 0 for d in shape
    ):
        raise ValueError(f"spec shape for {key!r} must be a tuple of ints >= 0, got {shape!r}")
    try:
        parsed = np.dtype(dtype)
    except TypeError as err:
        raise TypeError(f"spec dtype for {key!r} is not a NumPy dtype: {dtype!r}") from err
    if parsed.kind in "OV":
        raise TypeError(f"spec dtype for {key!r} must be a numeric or bool dtype, got {parsed}")
    return tuple(int(d) for d in shape), parsed
