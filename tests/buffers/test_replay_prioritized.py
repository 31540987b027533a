"""PrioritizedSampler / UniformSampler: frequencies, IS weights, priorities, beta, checkpoints."""

import numpy as np
import pytest
from scipy.stats import chisquare

from covermarl.buffers import PrioritizedSampler, Storage, UniformSampler, combine_td_errors

E = 4


def filled_storage(steps: int, capacity_steps: int = 25) -> Storage:
    s = Storage({"x": ((), np.int64)}, capacity_steps=capacity_steps, num_envs=E)
    for i in range(steps):
        s.add({"x": i * E + np.arange(E)})
    return s


def all_items(s: Storage) -> tuple[np.ndarray, np.ndarray]:
    return np.divmod(np.arange(len(s)), E)


def random_td(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.exponential(size=n) * (rng.random(n) > 0.1)  # some exact zeros too


@pytest.mark.parametrize("stratified", [False, True])
def test_frequencies_match_priorities(stratified: bool) -> None:
    s = filled_storage(25)  # 100 items
    per = PrioritizedSampler(s, alpha=0.6, eps=1e-6, stratified=stratified)
    rng = np.random.default_rng(123)
    t, e = all_items(s)
    td = random_td(rng, t.size)
    per.update_priorities(t, e, td)
    p = (td + 1e-6) ** 0.6
    batches = [per.sample(1000, rng) for _ in range(100)]
    draws = np.concatenate([b.t_idx * E + b.e_idx for b in batches])
    assert draws.size == 100_000
    counts = np.bincount(draws, minlength=t.size)
    expected = draws.size * p / p.sum()
    assert chisquare(counts, expected).pvalue > 0.001
    # the test has power: the same counts are far from uniform
    assert chisquare(counts, np.full(t.size, draws.size / t.size)).pvalue < 1e-12


def test_is_weights_closed_form() -> None:
    s = filled_storage(25)
    per = PrioritizedSampler(s, alpha=0.7, beta_start=0.4, beta_steps=10, eps=1e-3)
    rng = np.random.default_rng(5)
    t, e = all_items(s)
    td = random_td(rng, t.size)
    per.update_priorities(t, e, td)
    n = t.size
    prob = (td + 1e-3) ** 0.7 / ((td + 1e-3) ** 0.7).sum()
    for step in range(3):
        beta = 0.4 + 0.6 * step / 10
        assert per.beta == pytest.approx(beta)
        batch = per.sample(64, rng)
        w_all = (n * prob) ** -beta
        expected = w_all[batch.t_idx * E + batch.e_idx] / w_all.max()  # global max weight
        assert batch.weights.dtype == np.float32
        np.testing.assert_allclose(batch.weights, expected, rtol=1e-6)
        assert batch.weights.max() <= 1.0


def test_beta_anneals_linearly_to_one() -> None:
    per = PrioritizedSampler(filled_storage(3), beta_start=0.2, beta_steps=8)
    rng = np.random.default_rng(0)
    seen = []
    for _ in range(12):
        seen.append(per.beta)
        per.sample(4, rng)
    np.testing.assert_allclose(seen[:9], 0.2 + 0.8 * np.arange(9) / 8)
    assert seen[8:] == [1.0] * 4 and per.step == 12
    assert PrioritizedSampler(filled_storage(1), beta_steps=0).beta == 1.0


def test_schedule_step_can_be_restored() -> None:
    per = PrioritizedSampler(filled_storage(3), beta_start=0.2, beta_steps=8)
    per.set_schedule_step(4)
    assert per.step == 4 and per.beta == pytest.approx(0.2 + 0.8 * 4 / 8)
    with pytest.raises(ValueError, match="step"):
        per.set_schedule_step(-1)


def test_bad_priorities_raise_and_zero_td_is_positive() -> None:
    s = filled_storage(2)
    per = PrioritizedSampler(s, alpha=0.5, eps=1e-4)
    for bad in (-0.1, np.nan, np.inf):
        with pytest.raises(ValueError, match="priorities"):
            per.update_priorities([0], [0], [bad])
    per.update_priorities([0], [1], [0.0])
    assert per.tree.get(np.array([1]))[0] == pytest.approx(1e-4**0.5)
    with pytest.raises(ValueError, match="shape"):
        per.update_priorities([0, 1], [0, 1], [1.0])
    with pytest.raises(ValueError, match="filled rows"):
        per.update_priorities([2], [0], [1.0])  # row 2 holds no data yet
    with pytest.raises(ValueError, match="eps"):
        PrioritizedSampler(s, eps=0.0)
    with pytest.raises(ValueError, match="eps"):
        PrioritizedSampler(s, eps=-1e-6)
    with pytest.raises(ValueError, match="alpha"):
        PrioritizedSampler(s, alpha=1.5)


def test_new_and_overwritten_items_get_max_priority() -> None:
    s = filled_storage(3, capacity_steps=4)
    per = PrioritizedSampler(s, alpha=1.0, eps=0.5)
    leaves = per.tree.leaves()
    assert np.all(leaves[: 3 * E] == 1.0) and np.all(leaves[3 * E :] == 0.0)
    per.update_priorities([0, 1], [0, 2], [9.5, 0.0])  # p = 10, 0.5
    assert per.max_priority == 10.0
    s.add({"x": np.zeros(E, np.int64)})
    per.on_add()
    np.testing.assert_array_equal(per.tree.get(3 * E + np.arange(E)), 10.0)  # new row 3
    s.add({"x": np.zeros(E, np.int64)})  # overwrites row 0 (held the p=10 item)
    per.update_priorities([1], [1], [0.0])  # update catches up on the add first
    np.testing.assert_array_equal(per.tree.get(np.arange(E)), 10.0)
    assert per.tree.get(np.array([E + 2]))[0] == 0.5  # untouched row keeps its priority


def test_samples_only_filled_rows_and_empty_raises() -> None:
    s = Storage({"x": ((), np.int64)}, capacity_steps=10, num_envs=E)
    per, uni = PrioritizedSampler(s), UniformSampler(s)
    rng = np.random.default_rng(0)
    for sampler in (per, uni):
        with pytest.raises(ValueError, match="empty"):
            sampler.sample(8, rng)
    for i in range(3):
        s.add({"x": np.full(E, i)})
    for sampler in (per, uni):
        b = sampler.sample(500, rng)
        assert b.t_idx.dtype == np.int64 and b.e_idx.dtype == np.int64
        assert b.t_idx.max() < 3 and b.e_idx.max() < E
        with pytest.raises(TypeError, match="Generator"):
            sampler.sample(8, np.random.RandomState(0))  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="batch_size"):
            sampler.sample(0, rng)


def test_uniform_sampler_is_uniform_with_unit_weights() -> None:
    s = filled_storage(25)
    uni = UniformSampler(s)
    rng = np.random.default_rng(7)
    batch = uni.sample(100_000, rng)
    assert np.all(batch.weights == 1.0) and batch.weights.dtype == np.float32
    counts = np.bincount(batch.t_idx * E + batch.e_idx, minlength=len(s))
    assert chisquare(counts).pvalue > 0.001
    uni.update_priorities([0], [0], [1.0])  # accepted, no effect
    uni.load_state_dict(uni.state_dict())


def test_same_seed_same_batches() -> None:
    def run() -> np.ndarray:
        s = filled_storage(25)
        per = PrioritizedSampler(s)
        rng = np.random.default_rng(42)
        out = []
        for _ in range(5):
            b = per.sample(16, rng)
            per.update_priorities(b.t_idx, b.e_idx, rng.random(16))
            out.append(b.t_idx * E + b.e_idx)
        return np.concatenate(out)

    np.testing.assert_array_equal(run(), run())


def test_state_dict_round_trip_gives_identical_samples() -> None:
    rng = np.random.default_rng(1)
    s = filled_storage(30, capacity_steps=25)  # wrapped
    per = PrioritizedSampler(s, beta_steps=50)
    for _ in range(4):
        b = per.sample(32, rng)
        per.update_priorities(b.t_idx, b.e_idx, rng.exponential(size=32))
    s_state, p_state = s.state_dict(), per.state_dict()

    s2 = Storage({"x": ((), np.int64)}, capacity_steps=25, num_envs=E)
    s2.load_state_dict(s_state)
    per2 = PrioritizedSampler(s2, beta_steps=50)
    per2.load_state_dict(p_state)
    assert per2.beta == per.beta and per2.max_priority == per.max_priority
    np.testing.assert_array_equal(per2.tree.leaves(), per.tree.leaves())

    rng_a, rng_b = np.random.default_rng(9), np.random.default_rng(9)
    for i in range(3):
        for st in (s, s2):
            st.add({"x": np.full(E, 1000 + i)})
        a, b = per.sample(32, rng_a), per2.sample(32, rng_b)
        np.testing.assert_array_equal(a.t_idx, b.t_idx)
        np.testing.assert_array_equal(a.e_idx, b.e_idx)
        np.testing.assert_array_equal(a.weights, b.weights)
        td = np.arange(32) / 7.0
        per.update_priorities(a.t_idx, a.e_idx, td)
        per2.update_priorities(b.t_idx, b.e_idx, td)

    with pytest.raises(ValueError, match="alpha"):
        PrioritizedSampler(s2, alpha=0.5).load_state_dict(p_state)
    with pytest.raises(ValueError, match="leaves"):
        PrioritizedSampler(filled_storage(3, capacity_steps=5), beta_steps=50).load_state_dict(
            p_state
        )
    with pytest.raises(ValueError, match="kind"):
        per.load_state_dict({"kind": "uniform"})


def test_combine_td_errors() -> None:
    err = np.array([[1.0, -3.0, 2.0], [0.5, 0.5, 0.5]])
    np.testing.assert_allclose(combine_td_errors(err), [0.9 * 3 + 0.1 * 2, 0.5])
    np.testing.assert_allclose(combine_td_errors(err, eta=0.0), [2.0, 0.5])
    mask = np.array([[True, False, True], [False, False, True]])
    np.testing.assert_allclose(
        combine_td_errors(err, eta=0.5, mask=mask), [0.5 * 2 + 0.5 * 1.5, 0.5]
    )
    with pytest.raises(ValueError, match="eta"):
        combine_td_errors(err, eta=1.5)
    with pytest.raises(ValueError, match="\\(B, T\\)"):
        combine_td_errors(np.ones(3))
    with pytest.raises(ValueError, match="finite"):
        combine_td_errors(np.array([[np.nan]]))
    with pytest.raises(ValueError, match="at least one True"):
        combine_td_errors(err, mask=np.zeros((2, 3), bool))
