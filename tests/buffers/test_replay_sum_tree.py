"""SumTree against a plain NumPy reference under random batched updates."""

import numpy as np
import pytest

from covermarl.buffers import SumTree


def reference_find(leaves: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Leaf i with cumsum[i-1] <= v < cumsum[i], skipping empty leaves."""
    cum = np.cumsum(leaves)
    idx = np.searchsorted(cum, queries, side="right")
    return np.minimum(idx, np.flatnonzero(leaves > 0).max())


@pytest.mark.parametrize("capacity", [1, 2, 7, 100, 1000])
def test_matches_reference_under_random_batches(capacity: int) -> None:
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity)
    ref = np.zeros(capacity)
    for _ in range(50):
        idx = rng.integers(0, capacity, size=rng.integers(1, 64))
        vals = rng.exponential(size=idx.size) * (rng.random(idx.size) > 0.2)
        tree.update(idx, vals)
        for i, v in zip(idx, vals, strict=True):  # reference: a Python loop, last write wins
            ref[i] = v
        np.testing.assert_allclose(tree.total, ref.sum(), rtol=1e-9, atol=0)
        np.testing.assert_array_equal(tree.leaves(), ref)
        positive = ref[ref > 0]
        assert tree.min == (positive.min() if positive.size else np.inf)
        if ref.sum() > 0:
            # queries away from bucket edges (relative 1e-9) must match the reference exactly
            q = rng.random(200) * ref.sum()
            cum = np.cumsum(ref)
            far = np.min(np.abs(q[:, None] - cum[None, :]), axis=1) > 1e-9 * ref.sum()
            found = tree.find_prefix_sum(q)
            np.testing.assert_array_equal(found[far], reference_find(ref, q[far]))
            assert np.all(ref[found] > 0)  # never an empty slot


def test_duplicate_indices_last_write_wins() -> None:
    tree = SumTree(8)
    tree.update(np.array([3, 3, 5, 3, 5]), np.array([1.0, 2.0, 4.0, 7.0, 0.5]))
    assert tree.get(np.array([3, 5])).tolist() == [7.0, 0.5]
    assert tree.total == 7.5 and tree.min == 0.5
    tree.update(np.array([5, 5]), np.array([0.0, 9.0]))
    assert tree.total == 16.0


def test_prefix_sum_edges_and_empty_slots() -> None:
    tree = SumTree(6)
    tree.update(np.array([0, 1, 2, 4]), np.array([1.0, 0.0, 2.0, 3.0]))
    found = tree.find_prefix_sum(np.array([0.0, 0.999, 1.0, 2.999, 3.0, 5.999, 6.0]))
    assert found.tolist() == [0, 0, 2, 2, 4, 4, 4]  # 6.0 = total -> last positive leaf


def test_set_all_rebuilds() -> None:
    rng = np.random.default_rng(0)
    vals = rng.random(37)
    vals[5] = 0.0
    a, b = SumTree(37), SumTree(37)
    a.set_all(vals)
    b.update(np.arange(37), vals)
    assert a.total == pytest.approx(vals.sum(), rel=1e-12)
    assert a.min == b.min == vals[vals > 0].min()
    q = rng.random(100) * vals.sum()
    np.testing.assert_array_equal(a.find_prefix_sum(q), b.find_prefix_sum(q))


def test_rejects_bad_input() -> None:
    tree = SumTree(4)
    with pytest.raises(ValueError, match="empty tree"):
        tree.find_prefix_sum(np.array([0.0]))
    with pytest.raises(ValueError, match="finite and >= 0"):
        tree.update(np.array([0]), np.array([-1.0]))
    with pytest.raises(ValueError, match="finite and >= 0"):
        tree.update(np.array([0]), np.array([np.nan]))
    with pytest.raises(ValueError, match="lie in"):
        tree.update(np.array([4]), np.array([1.0]))
    with pytest.raises(TypeError, match="integer"):
        tree.update(np.array([0.5]), np.array([1.0]))
    tree.update(np.array([1]), np.array([2.0]))
    with pytest.raises(ValueError, match="queries"):
        tree.find_prefix_sum(np.array([2.5]))
    with pytest.raises(ValueError, match="queries"):
        tree.find_prefix_sum(np.array([np.nan]))
    with pytest.raises(ValueError, match="capacity"):
        SumTree(0)
