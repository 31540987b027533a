"""SequenceSampler: windows stay in one env stream, behind the write head, reset-flagged."""

import numpy as np
import pytest

from covermarl.buffers import SequenceBatch, SequenceSampler, Storage, combine_td_errors

E = 3
SPECS = {"first": ((), bool), "episode": ((), np.int64), "step": ((), np.int64)}


def fill(storage: Storage, steps: int, rng: np.random.Generator, state: dict) -> None:
    """Append `steps` env steps; episodes of random length, ids unique per env."""
    for _ in range(steps):
        first = rng.random(E) < 0.25
        state["ep"] = state["ep"] + first * np.arange(1, E + 1) * 1000  # new unique ids
        storage.add({"first": first, "episode": state["ep"].copy(), "step": np.full(E, state["t"])})
        state["t"] += 1


def new_stream(capacity_steps: int = 20) -> tuple[Storage, dict]:
    return Storage(SPECS, capacity_steps=capacity_steps, num_envs=E), {
        "ep": np.arange(E, dtype=np.int64),
        "t": 0,
    }


def check_windows(storage: Storage, batch: SequenceBatch, burn_in: int, window: int) -> None:
    b = len(batch.e_idx)
    assert batch.t_idx.shape == (b, window) and batch.loss_mask.shape == (b, window)
    assert batch.t_idx.dtype == np.int64 and batch.loss_mask.dtype == np.bool_
    assert not batch.loss_mask[:, :burn_in].any() and batch.loss_mask[:, burn_in:].all()
    data = storage.gather(batch.t_idx, batch.e_idx)
    # consecutive env steps: never across the write head, never wrapping newest -> oldest
    assert np.all(np.diff(data["step"], axis=1) == 1)
    assert data["step"].max() < storage.steps_added  # nothing from the future
    # an episode change happens only on a step flagged `first`
    changed = np.diff(data["episode"], axis=1) != 0
    assert np.all(data["first"][:, 1:][changed])


@pytest.mark.parametrize("prioritized", [False, True])
@pytest.mark.parametrize(("seq_len", "burn_in"), [(1, 0), (4, 2), (6, 0), (3, 5)])
def test_windows_valid_through_wraparound(prioritized: bool, seq_len: int, burn_in: int) -> None:
    rng = np.random.default_rng(seq_len * 10 + burn_in)
    storage, state = new_stream()
    sampler = SequenceSampler(storage, seq_len, burn_in, prioritized=prioritized)
    window = seq_len + burn_in
    for chunk in [window, 3, 7, 1, 20, 13]:  # wraps the 20-row ring several times
        fill(storage, chunk, rng, state)
        if prioritized and rng.random() < 0.5:
            sampler.on_add()  # sometimes call the hook, sometimes let sample() catch up
        batch = sampler.sample(256, rng)
        check_windows(storage, batch, burn_in, window)
        if prioritized:
            td = combine_td_errors(rng.normal(size=(256, window)), mask=batch.loss_mask)
            sampler.update_priorities(batch.t_idx, batch.e_idx, td)
        else:
            assert np.all(batch.weights == 1.0)
        # uniform draws land only on valid starts, and the count of those is right
        if not prioritized:
            starts = set(zip(batch.t_idx[:, 0].tolist(), batch.e_idx.tolist(), strict=True))
            valid = {(t, e) for t in sampler.valid_start_rows().tolist() for e in range(E)}
            assert starts <= valid
            assert len(valid) == sampler.num_valid_starts


@pytest.mark.parametrize("window", [1, 2, 5])
def test_priority_leaves_are_exactly_the_valid_starts(window: int) -> None:
    rng = np.random.default_rng(window)
    storage, state = new_stream(capacity_steps=8)
    sampler = SequenceSampler(storage, seq_len=window, prioritized=True, alpha=1.0, eps=0.1)
    core = sampler.core
    assert core is not None
    for chunk in [1, 1, 3, 2, 7, 9, 30]:
        fill(storage, chunk, rng, state)
        sampler.on_add()
        positive = set(np.flatnonzero(core.tree.leaves() > 0).tolist())
        expected = {t * E + e for t in sampler.valid_start_rows().tolist() for e in range(E)}
        assert positive == expected
        if expected:
            b = sampler.sample(16, rng)
            sampler.update_priorities(b.t_idx[:, 0], b.e_idx, rng.exponential(size=16))


def test_new_starts_get_max_priority_and_stale_updates_are_skipped() -> None:
    rng = np.random.default_rng(0)
    storage, state = new_stream(capacity_steps=6)
    sampler = SequenceSampler(storage, seq_len=2, burn_in=1, prioritized=True, alpha=1.0, eps=1.0)
    core = sampler.core
    assert core is not None
    fill(storage, 6, rng, state)  # full; valid start rows 0..3
    batch = sampler.sample(64, rng)
    sampler.update_priorities(batch.t_idx, batch.e_idx, np.full(64, 9.0))  # p = 10
    assert core.max_priority == 10.0
    fill(storage, 1, rng, state)  # overwrites row 0; row 4 becomes a valid start
    sampler.on_add()
    np.testing.assert_array_equal(core.tree.get(np.arange(E)), 0.0)  # row 0: no longer valid
    np.testing.assert_array_equal(core.tree.get(4 * E + np.arange(E)), 10.0)
    # a late update for the old row-0 windows must not make them drawable again
    stale = batch.t_idx[:, 0] == 0
    assert stale.any()
    sampler.update_priorities(batch.t_idx[stale], batch.e_idx[stale], np.ones(stale.sum()))
    np.testing.assert_array_equal(core.tree.get(np.arange(E)), 0.0)
    check_windows(storage, sampler.sample(200, rng), 1, 3)


def test_sequence_state_dict_round_trip() -> None:
    rng = np.random.default_rng(3)
    storage, state = new_stream()
    sampler = SequenceSampler(storage, seq_len=3, burn_in=2, prioritized=True, beta_steps=10)
    fill(storage, 27, rng, state)
    b = sampler.sample(32, rng)
    sampler.update_priorities(b.t_idx, b.e_idx, rng.exponential(size=32))
    storage2 = Storage(SPECS, capacity_steps=20, num_envs=E)
    storage2.load_state_dict(storage.state_dict())
    sampler2 = SequenceSampler(storage2, seq_len=3, burn_in=2, prioritized=True, beta_steps=10)
    sampler2.load_state_dict(sampler.state_dict())
    ra, rb = np.random.default_rng(4), np.random.default_rng(4)
    for x, y in [(sampler.sample(16, ra), sampler2.sample(16, rb)) for _ in range(3)]:
        for f in ("t_idx", "e_idx", "weights", "loss_mask"):
            np.testing.assert_array_equal(getattr(x, f), getattr(y, f))
    with pytest.raises(ValueError, match="seq_len"):
        SequenceSampler(storage2, seq_len=4, burn_in=1, prioritized=True).load_state_dict(
            sampler.state_dict()
        )


def test_rejects_bad_setup() -> None:
    storage, state = new_stream(capacity_steps=5)
    with pytest.raises(ValueError, match="'first'"):
        SequenceSampler(Storage({"x": ((), np.float32)}, 5, E), seq_len=2)
    with pytest.raises(ValueError, match="'first'"):
        SequenceSampler(Storage({"first": ((), np.uint8)}, 5, E), seq_len=2)
    with pytest.raises(ValueError, match="exceeds capacity_steps"):
        SequenceSampler(storage, seq_len=4, burn_in=2)
    with pytest.raises(ValueError, match="seq_len"):
        SequenceSampler(storage, seq_len=0)
    sampler = SequenceSampler(storage, seq_len=3, burn_in=1)
    fill(storage, 3, np.random.default_rng(0), state)
    with pytest.raises(ValueError, match="at least L=4"):
        sampler.sample(2, np.random.default_rng(0))
