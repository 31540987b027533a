"""The PPO pieces against plain references: masked categorical, GAE with terminations,
truncations and auto-resets, the clipped losses, value normalisation and PopArt."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from covermarl.algos import ppo_ops as ops


def random_masks(rng: np.random.Generator, n: int, a: int = 5) -> torch.Tensor:
    mask = rng.random((n, a)) < 0.4
    mask[:, -1] = True  # NoOp is always allowed
    return torch.from_numpy(mask)


def test_masked_actions_are_never_sampled_fuzzed() -> None:
    rng = np.random.default_rng(0)
    gen = torch.Generator().manual_seed(0)
    for trial in range(30):
        mask = random_masks(rng, 4096)
        # huge logits on the masked actions: a soft mask (e.g. -1e9 added) would still lose
        scale = 10.0 ** rng.integers(0, 30)
        logits = torch.from_numpy(rng.normal(0, 1, (4096, 5)).astype(np.float32)) * scale
        logits = torch.where(mask, logits, torch.full_like(logits, 3e38))
        a = ops.sample_masked(logits, mask, gen)
        assert bool(mask.gather(1, a[:, None]).all()), trial
        logp = ops.masked_log_probs(logits, mask)
        assert bool(torch.isfinite(logp).all())
        assert bool(torch.isfinite(ops.masked_entropy(logits, mask)).all())


def test_sampling_follows_the_masked_softmax() -> None:
    gen = torch.Generator().manual_seed(1)
    logits = torch.tensor([[0.0, 1.0, 2.0, -1.0, 0.5]]).repeat(50_000, 1)
    mask = torch.tensor([[True, False, True, True, True]]).repeat(50_000, 1)
    a = ops.sample_masked(logits, mask, gen)
    freq = torch.bincount(a, minlength=5).double() / a.numel()
    allowed = torch.tensor([0.0, 2.0, -1.0, 0.5])
    expect = torch.zeros(5, dtype=torch.float64)
    expect[[0, 2, 3, 4]] = torch.softmax(allowed.double(), 0)
    assert torch.allclose(freq, expect, atol=8e-3)


def test_masked_log_probs_and_entropy_match_a_plain_reference() -> None:
    rng = np.random.default_rng(2)
    logits = torch.from_numpy(rng.normal(0, 3, (64, 5)).astype(np.float32))
    mask = random_masks(rng, 64)
    logp = ops.masked_log_probs(logits, mask)
    ent = ops.masked_entropy(logits, mask)
    for i in range(64):
        allowed = [j for j in range(5) if mask[i, j]]
        z = logits[i, allowed].double()
        ref = z - torch.logsumexp(z, 0)
        assert torch.allclose(logp[i, allowed].double(), ref, atol=1e-5)
        assert abs(float(ent[i]) + float((ref.exp() * ref).sum())) < 1e-5
        # masked probabilities are exactly zero
        assert float(logp[i].exp()[~mask[i]].sum()) == 0.0
    # gradients stay finite through masked entries
    logits.requires_grad_(True)
    ops.masked_entropy(logits, mask).sum().backward()
    assert logits.grad is not None and bool(torch.isfinite(logits.grad).all())
    assert float(logits.grad[~mask].abs().sum()) == 0.0


def reference_gae(
    r: np.ndarray,
    v: np.ndarray,
    last_v: np.ndarray,
    term: np.ndarray,
    trunc: np.ndarray,
    boot: np.ndarray,
    gamma: float,
    lam: float,
) -> np.ndarray:
    """Scalar loops: per env and agent, walk back through the rollout."""
    t_len, e, k = r.shape
    adv = np.zeros_like(r)
    for env in range(e):
        for agent in range(k):
            acc = 0.0
            for t in reversed(range(t_len)):
                if term[t, env]:
                    nv, cont = 0.0, 0.0
                elif trunc[t, env]:
                    nv, cont = boot[t, env, agent], 0.0
                else:
                    nv = v[t + 1, env, agent] if t + 1 < t_len else last_v[env, agent]
                    cont = 1.0
                delta = r[t, env, agent] + gamma * nv - v[t, env, agent]
                acc = delta + gamma * lam * cont * acc
                adv[t, env, agent] = acc
    return adv


def test_gae_matches_hand_computed_reference_with_terminations_truncations_resets() -> None:
    rng = np.random.default_rng(3)
    t_len, e, k = 12, 3, 2
    r = rng.normal(size=(t_len, e, k)).astype(np.float32)
    v = rng.normal(size=(t_len, e, k)).astype(np.float32)
    last_v = rng.normal(size=(e, k)).astype(np.float32)
    boot = rng.normal(size=(t_len, e, k)).astype(np.float32)
    term = np.zeros((t_len, e), dtype=bool)
    trunc = np.zeros((t_len, e), dtype=bool)
    term[3, 0] = True  # env 0: terminates, auto-resets, then is truncated
    trunc[8, 0] = True
    trunc[11, 1] = True  # env 1: truncated on the very last step
    term[0, 2] = term[5, 2] = True  # env 2: two terminations
    boot[~trunc] = 1e6  # only read where truncated
    nxt = ops.next_state_values(v, last_v, trunc, boot)
    adv, ret = ops.gae(r, v, nxt, term, term | trunc, 0.97, 0.9)
    ref = reference_gae(r, v, last_v, term, trunc, boot, 0.97, 0.9)
    np.testing.assert_allclose(adv, ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, ref + v, rtol=1e-5, atol=1e-5)
    # a hand-checked number: env 2, step 5 terminates -> A = r - V
    assert adv[5, 2, 0] == pytest.approx(r[5, 2, 0] - v[5, 2, 0], abs=1e-6)
    # env 1, last step truncated -> A = r + gamma * V(final_obs) - V
    assert adv[11, 1, 1] == pytest.approx(r[11, 1, 1] + 0.97 * boot[11, 1, 1] - v[11, 1, 1])


def reference_surrogate(logp: np.ndarray, old: np.ndarray, adv: np.ndarray, clip: float) -> float:
    total = 0.0
    for lp, ol, a in zip(logp.ravel(), old.ravel(), adv.ravel(), strict=True):
        ratio = float(np.exp(lp - ol))
        clipped = min(max(ratio, 1 - clip), 1 + clip)
        total += -min(ratio * a, clipped * a)
    return total / logp.size


def test_clipped_surrogate_and_value_loss_match_plain_references() -> None:
    rng = np.random.default_rng(4)
    logp = rng.normal(-1.5, 0.5, (40, 3))
    old = logp + rng.normal(0, 0.4, (40, 3))
    adv = rng.normal(size=(40, 3))
    loss, kl, clipfrac = ops.clipped_surrogate(
        torch.tensor(logp), torch.tensor(old), torch.tensor(adv), 0.2
    )
    assert float(loss) == pytest.approx(reference_surrogate(logp, old, adv, 0.2), rel=1e-9)
    ratio = np.exp(logp - old)
    assert float(clipfrac) == pytest.approx(float(np.mean(np.abs(ratio - 1) > 0.2)))
    assert float(kl) == pytest.approx(float(np.mean(ratio - 1 - np.log(ratio))))

    v, v_old, target = (rng.normal(size=50) for _ in range(3))
    plain = 0.5 * np.mean((v - target) ** 2)
    got = ops.value_loss(torch.tensor(v), torch.tensor(v_old), torch.tensor(target), None)
    assert float(got) == pytest.approx(plain)
    ref = 0.0
    for a, b, c in zip(v, v_old, target, strict=True):
        vc = b + min(max(a - b, -0.1), 0.1)
        ref += max((a - c) ** 2, (vc - c) ** 2)
    got = ops.value_loss(torch.tensor(v), torch.tensor(v_old), torch.tensor(target), 0.1)
    assert float(got) == pytest.approx(0.5 * ref / 50)


def test_value_norm_tracks_mean_and_std_and_popart_preserves_outputs() -> None:
    rng = np.random.default_rng(5)
    norm = ops.ValueNorm(eps=0.0)
    batches = [rng.normal(3.0, 7.0, size=n) for n in (100, 37, 500)]
    layer = nn.Linear(4, 1).double()
    x = torch.tensor(rng.normal(size=(9, 4)))
    before = None
    for i, b in enumerate(batches):
        if i:
            before = norm.denormalize(layer(x)).detach().clone()
        norm.update(b, popart_layer=layer)
        if before is not None:
            after = norm.denormalize(layer(x)).detach()
            assert torch.allclose(before, after, atol=1e-9)
    allv = np.concatenate(batches)
    assert float(norm.mean) == pytest.approx(allv.mean())
    assert float(norm.std) == pytest.approx(allv.std())
    y = torch.tensor([1.0, -2.0], dtype=torch.float64)
    assert torch.allclose(norm.denormalize(norm.normalize(y)), y)
