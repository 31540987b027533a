"""The fast paths of map generation against plain references: the bit-packed flood fill
and the labelling in `connected`, repeated row minima in `smallest`, the blocked in-place
SplitMix64 in `covermarl.env.rng`."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from covermarl.env import maps
from covermarl.env import rng as hrng


def one_region(static: np.ndarray) -> np.ndarray:
    """(D,H,W) -> (D,): reference, one label call per map."""
    return np.array([ndimage.label(~s)[1] == 1 for s in static])


@pytest.mark.parametrize(
    "h,w", [(1, 1), (1, 9), (9, 1), (3, 3), (10, 10), (20, 20), (6, 24), (6, 25), (4, 53), (4, 54)]
)
def test_connected_paths_match_labelling_each_map(h: int, w: int) -> None:
    rng = np.random.default_rng(h * 100 + w)
    for density in (0.0, 0.15, 0.3, 0.5, 0.8, 1.0):
        for d in (1, 7, 300):
            static = rng.random((d, h, w)) < density
            ref = one_region(static)
            assert (maps.connected(static) == ref).all()
            assert (maps._connected_label(static) == ref).all()
            if w <= maps._BIT_WIDTH:
                assert (maps._connected_bits(static) == ref).all()


def test_bit_fill_follows_a_long_corridor() -> None:
    """A snake through the whole map needs many fill rounds; cutting it disconnects."""
    h, w = 11, 10
    snake = np.ones((h, w), dtype=bool)
    snake[::2] = False
    for r in range(1, h, 2):
        snake[r, w - 1 if r % 4 == 1 else 0] = False
    cut = snake.copy()
    cut[h // 2, :] = True
    static = np.stack([snake, cut] * 300)
    assert (maps._connected_bits(static) == np.tile([True, False], 300)).all()


@pytest.mark.parametrize("kind", ["float", "ties", "inf", "nan", "int"])
@pytest.mark.parametrize("n", [1, 3, 16, 17, 25])
def test_smallest_is_a_stable_argsort_prefix(kind: str, n: int) -> None:
    rng = np.random.default_rng(n)
    prio: np.ndarray = {
        "float": rng.random((200, 25)),
        "ties": rng.integers(0, 3, (200, 25)).astype(float),
        "inf": np.where(rng.random((200, 25)) < 0.6, np.inf, rng.integers(0, 3, (200, 25))),
        "nan": np.where(rng.random((200, 25)) < 0.1, np.nan, rng.random((200, 25))),
        "int": rng.integers(0, 4, (200, 25)),
    }[kind]
    before = prio.copy()
    got = maps.smallest(prio, n)
    assert np.array_equal(got, np.argsort(before, axis=1, kind="stable")[:, :n])
    assert np.array_equal(prio, before, equal_nan=True)  # the input is left alone


def _splitmix_reference(x: int) -> int:
    m = (1 << 64) - 1
    z = (x + 0x9E3779B97F4A7C15) & m
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & m
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & m
    return z ^ (z >> 31)


def test_splitmix64_blocks_layouts_and_scalars() -> None:
    assert int(hrng.splitmix64(0)) == 0xE220A8397B1DCDAF
    rng = np.random.default_rng(0)
    x = rng.integers(0, 2**64, (5 * hrng._BLOCK + 5,), dtype=np.uint64)
    ref = np.array([_splitmix_reference(int(v)) for v in x], dtype=np.uint64)
    kept = x.copy()
    assert np.array_equal(hrng.splitmix64(x), ref)
    assert np.array_equal(x, kept)  # not mixed in place
    grid = x[: 301 * 400].reshape(301, 400)
    want = ref[: 301 * 400].reshape(301, 400)
    for view, expected in [(grid, want), (np.asfortranarray(grid), want), (grid.T, want.T)]:
        assert np.array_equal(hrng.splitmix64(view), expected)
    assert np.array_equal(hrng.splitmix64(grid[:, ::3]), want[:, ::3])


def test_hash_uniform_is_the_top_53_bits() -> None:
    keys = np.arange(5, dtype=np.uint64)[:, None]
    cells = np.arange(hrng._BLOCK // 2)[None, :]
    u = hrng.hash_u64(keys, 7, cells)
    assert np.array_equal(hrng.hash_uniform(keys, 7, cells), (u >> np.uint64(11)) * 2.0**-53)
    scalar = hrng.hash_uniform(np.uint64(3), 1, 2)
    assert isinstance(scalar, np.float64)
    assert scalar == float(hrng.hash_u64(np.uint64(3), 1, 2) >> np.uint64(11)) * 2.0**-53
