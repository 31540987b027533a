"""Storage: add/gather round trip, ring wrap-around, spec errors, checkpoint round trip."""

import numpy as np
import pytest

from covermarl.buffers import Storage

E = 3


def make_storage(capacity_steps: int = 4) -> Storage:
    return Storage(
        {"grid": ((2, 2), np.uint8), "r": ((), np.float32), "first": ((), bool)},
        capacity_steps=capacity_steps,
        num_envs=E,
    )


def step_value(i: int) -> dict[str, np.ndarray]:
    """Step i: every value encodes (i, e) so gathers can be checked exactly."""
    e = np.arange(E)
    return {
        "grid": np.broadcast_to((10 * i + e)[:, None, None], (E, 2, 2)).astype(np.uint8),
        "r": (i + e / 10).astype(np.float32),
        "first": (e + i) % 2 == 0,
    }


def test_preallocates_compact_arrays() -> None:
    s = make_storage(5)
    assert s.data["grid"].shape == (5, E, 2, 2) and s.data["grid"].dtype == np.uint8
    assert s.data["first"].dtype == np.bool_
    assert s.nbytes == 5 * E * (4 * 1 + 4 + 1)
    assert len(s) == 0 and s.capacity == 5 * E


def test_add_gather_round_trip() -> None:
    s = make_storage(4)
    for i in range(3):
        s.add(step_value(i))
    assert len(s) == 3 * E and s.steps_filled == 3 and s.cursor == 3
    t = np.array([0, 2, 1, 2])
    e = np.array([1, 0, 2, 2])
    out = s.gather(t, e)
    assert out["grid"].shape == (4, 2, 2) and out["grid"].dtype == np.uint8
    np.testing.assert_array_equal(out["grid"][:, 0, 0], 10 * t + e)
    np.testing.assert_allclose(out["r"], t + e / 10, rtol=1e-6)
    np.testing.assert_array_equal(out["first"], (e + t) % 2 == 0)
    assert set(s.gather(t, e, keys=["r"])) == {"r"}


def test_gather_broadcasts_windows() -> None:
    s = make_storage(4)
    for i in range(4):
        s.add(step_value(i))
    t = np.array([[0, 1, 2], [1, 2, 3]])
    out = s.gather(t, np.array([2, 0]))
    assert out["grid"].shape == (2, 3, 2, 2)
    np.testing.assert_array_equal(out["grid"][:, :, 0, 0], 10 * t + np.array([[2], [0]]))


def test_ring_wraps_and_overwrites_oldest() -> None:
    s = make_storage(4)
    for i in range(6):
        s.add(step_value(i))
    assert s.full and len(s) == 4 * E and s.steps_filled == 4 and s.steps_added == 6
    assert s.cursor == 2 and s.oldest == 2
    np.testing.assert_array_equal(s.valid_rows(), [2, 3, 0, 1])
    # rows 0 and 1 now hold steps 4 and 5
    np.testing.assert_array_equal(s.gather([0, 1, 2], [0, 0, 0])["grid"][:, 0, 0], [40, 50, 20])


def test_valid_rows_before_full() -> None:
    s = make_storage(4)
    s.add(step_value(0))
    s.add(step_value(1))
    np.testing.assert_array_equal(s.valid_rows(), [0, 1])


def test_add_rejects_bad_keys_shapes_dtypes() -> None:
    s = make_storage()
    good = step_value(0)
    with pytest.raises(ValueError, match="missing \\['r'\\]"):
        s.add({k: v for k, v in good.items() if k != "r"})
    with pytest.raises(ValueError, match="unknown \\['extra'\\]"):
        s.add({**good, "extra": np.zeros(E)})
    with pytest.raises(ValueError, match="step\\['grid'\\] has shape"):
        s.add({**good, "grid": np.zeros((E, 3, 2), np.uint8)})
    with pytest.raises(ValueError, match="step\\['r'\\] has shape"):
        s.add({**good, "r": np.zeros(E + 1, np.float32)})
    with pytest.raises(TypeError, match="step\\['grid'\\] has dtype float64"):
        s.add({**good, "grid": np.zeros((E, 2, 2))})
    with pytest.raises(TypeError, match="step\\['first'\\]"):
        s.add({**good, "first": np.zeros(E, np.int64)})
    assert len(s) == 0 and s.cursor == 0  # nothing half-written


def test_add_accepts_same_kind_casts() -> None:
    s = make_storage()
    s.add({**step_value(0), "grid": np.ones((E, 2, 2), np.int64), "r": np.ones(E)})
    assert s.data["grid"].dtype == np.uint8 and s.data["grid"][0].sum() == 4 * E


def test_gather_rejects_bad_indices() -> None:
    s = make_storage()
    s.add(step_value(0))
    with pytest.raises(ValueError, match="steps_filled"):
        s.gather([1], [0])  # row 1 not written yet
    with pytest.raises(ValueError, match="e_idx"):
        s.gather([0], [E])
    with pytest.raises(TypeError, match="integer"):
        s.gather([0.0], [0])
    with pytest.raises(ValueError, match="unknown key"):
        s.gather([0], [0], keys=["nope"])


def test_constructor_rejects_bad_specs() -> None:
    with pytest.raises(ValueError, match="capacity_steps"):
        Storage({"a": ((), np.float32)}, capacity_steps=0, num_envs=1)
    with pytest.raises(ValueError, match="non-empty"):
        Storage({}, capacity_steps=2, num_envs=1)
    with pytest.raises(ValueError, match="'a'"):
        Storage({"a": ((-1,), np.float32)}, capacity_steps=2, num_envs=1)
    with pytest.raises(TypeError, match="'a'"):
        Storage({"a": ((2,), "not-a-dtype")}, capacity_steps=2, num_envs=1)


def test_state_dict_round_trip_and_validation() -> None:
    s = make_storage(4)
    for i in range(5):
        s.add(step_value(i))
    state = s.state_dict()
    s.add(step_value(99))  # the state holds copies, unaffected
    restored = make_storage(4)
    restored.load_state_dict(state)
    assert (restored.cursor, restored.steps_filled, restored.steps_added) == (1, 4, 5)
    for key in ("grid", "r", "first"):
        np.testing.assert_array_equal(restored.data[key], state["data"][key])
    np.testing.assert_array_equal(restored.data["grid"][0, :, 0, 0], [40, 41, 42])

    with pytest.raises(ValueError, match="capacity_steps"):
        make_storage(5).load_state_dict(state)
    bad = {**state, "data": {**state["data"], "r": np.zeros((4, E), np.float64)}}
    with pytest.raises(ValueError, match="data\\['r'\\]"):
        make_storage(4).load_state_dict(bad)
    with pytest.raises(ValueError, match="cursor"):
        make_storage(4).load_state_dict({**state, "cursor": 3})
