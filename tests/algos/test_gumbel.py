"""Tests for the masked Gumbel-softmax helpers."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
import torch

from covermarl.algos.gumbel import (
    gumbel_softmax_sample,
    gumbel_softmax_st,
    masked_entropy,
    masked_logits,
    onehot_argmax,
)

torch.set_num_threads(1)


def _mask(rows: list[list[int]]) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.bool)


def test_masked_logits_finite_and_keeps_allowed() -> None:
    logits = torch.randn(3, 5)
    mask = _mask([[1, 0, 1, 0, 1], [1, 1, 1, 1, 1], [0, 0, 0, 0, 1]])
    z = masked_logits(logits, mask)
    assert torch.isfinite(z).all()
    assert torch.equal(z[mask], logits[mask])
    assert (z[~mask] <= -1e8).all()


def test_st_forward_is_exact_one_hot_and_gradient_flows() -> None:
    torch.manual_seed(0)
    logits = torch.randn(64, 5, requires_grad=True)
    mask = torch.ones(64, 5, dtype=torch.bool)
    mask[:, 2] = False
    y = gumbel_softmax_st(logits, mask, tau=0.7)
    assert y.shape == (64, 5)
    assert torch.equal(y.detach().sum(-1), torch.ones(64))
    assert set(y.detach().unique().tolist()) <= {0.0, 1.0}
    # A weighted sum of the sample backpropagates non-zero gradients to the allowed logits.
    w = torch.randn(5)
    (y * w).sum().backward()
    assert logits.grad is not None
    assert torch.isfinite(logits.grad).all()
    assert logits.grad[:, [0, 1, 3, 4]].abs().sum() > 0
    # Masked logits get no gradient.
    assert torch.equal(logits.grad[:, 2], torch.zeros(64))


def test_masked_actions_never_sampled_over_many_draws() -> None:
    gen = torch.Generator().manual_seed(1)
    n = 20_000
    # The masked action has by far the largest logit: it must still never be picked.
    logits = torch.tensor([[0.0, 50.0, 0.0, -3.0, 1.0]]).expand(n, 5)
    mask = _mask([[1, 0, 1, 1, 1]]).expand(n, 5)
    y = gumbel_softmax_st(logits, mask, tau=1.0, generator=gen)
    idx = y.argmax(-1)
    assert not (idx == 1).any()
    counts = torch.bincount(idx, minlength=5)
    # All allowed actions do appear, with frequencies close to the softmax over allowed ones.
    assert (counts[[0, 2, 3, 4]] > 0).all()
    p = torch.softmax(torch.tensor([0.0, 0.0, -3.0, 1.0]), 0)
    assert torch.allclose(counts[[0, 2, 3, 4]].float() / n, p, atol=0.02)


def test_soft_sample_zero_on_masked_and_normalised() -> None:
    logits = torch.randn(10, 5)
    mask = torch.rand(10, 5) > 0.4
    mask[:, 4] = True
    y = gumbel_softmax_sample(logits, mask, tau=0.5, generator=torch.Generator().manual_seed(0))
    assert torch.equal(y[~mask], torch.zeros(int((~mask).sum())))
    assert torch.allclose(y.sum(-1), torch.ones(10))


def test_generator_makes_samples_reproducible() -> None:
    logits = torch.randn(32, 5)
    mask = torch.ones(32, 5, dtype=torch.bool)
    a = gumbel_softmax_st(logits, mask, generator=torch.Generator().manual_seed(7))
    b = gumbel_softmax_st(logits, mask, generator=torch.Generator().manual_seed(7))
    c = gumbel_softmax_st(logits, mask, generator=torch.Generator().manual_seed(8))
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


@pytest.mark.parametrize(
    "fn",
    [
        masked_logits,
        onehot_argmax,
        masked_entropy,
        gumbel_softmax_st,
        gumbel_softmax_sample,
    ],
)
def test_all_masked_row_raises(fn: Callable[..., torch.Tensor]) -> None:
    logits = torch.randn(2, 5)
    mask = _mask([[1, 1, 1, 1, 1], [0, 0, 0, 0, 0]])
    with pytest.raises(ValueError, match="no allowed action"):
        fn(logits, mask)


def test_bad_mask_inputs_raise() -> None:
    logits = torch.randn(2, 5)
    with pytest.raises(ValueError, match="mask shape"):
        masked_logits(logits, torch.ones(2, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match="bool"):
        masked_logits(logits, torch.ones(2, 5))
    with pytest.raises(ValueError, match="tau"):
        gumbel_softmax_st(logits, torch.ones(2, 5, dtype=torch.bool), tau=0.0)


def test_argmax_respects_mask() -> None:
    logits = torch.tensor([[5.0, 1.0, 2.0, 0.0, -1.0], [0.0, 0.0, 0.0, 9.0, 0.0]])
    mask = _mask([[0, 1, 1, 1, 1], [1, 1, 1, 1, 1]])
    y = onehot_argmax(logits, mask)
    assert torch.equal(y, torch.tensor([[0.0, 0, 1, 0, 0], [0, 0, 0, 1, 0]]))


def test_argmax_batched_leading_dims() -> None:
    logits = torch.randn(4, 3, 5)
    mask = torch.ones(4, 3, 5, dtype=torch.bool)
    mask[..., :4] = False
    assert torch.equal(onehot_argmax(logits, mask).argmax(-1), torch.full((4, 3), 4))


def test_masked_entropy_values_and_gradient() -> None:
    mask = _mask([[1, 1, 0, 0, 0], [1, 1, 1, 1, 1], [0, 0, 0, 0, 1]])
    logits = torch.zeros(3, 5, requires_grad=True)
    h = masked_entropy(logits, mask)
    assert torch.allclose(h, torch.tensor([math.log(2), math.log(5), 0.0]), atol=1e-6)
    logits2 = torch.randn(3, 5, requires_grad=True)
    masked_entropy(logits2, mask).sum().backward()
    assert logits2.grad is not None and torch.isfinite(logits2.grad).all()
