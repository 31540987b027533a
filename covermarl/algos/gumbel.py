"""Masked categorical helpers for discrete MADDPG: straight-through Gumbel-softmax, argmax, entropy.

The actors output raw logits ``(..., A)`` (``A = 5`` actions); the softmax lives here, applied
after the action mask. A mask is a bool tensor of the same shape, True = allowed (see
``docs/interfaces.md``). Masked entries are replaced by a large *finite* negative number, never
``-inf``: ``-inf`` turns into NaN in ``softmax`` backward and in ``0 * log 0`` terms, while a
finite ``-1e9`` simply gets probability ``exp(-1e9) == 0``.

Every function raises ``ValueError`` when a row has no allowed action: such a row has no valid
distribution, and silently picking an action there would hide an environment bug.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = [
    "gumbel_softmax_sample",
    "gumbel_softmax_st",
    "mask_fill_value",
    "masked_entropy",
    "masked_logits",
    "onehot_argmax",
]


def mask_fill_value(dtype: torch.dtype) -> float:
    """The finite value that replaces masked logits for ``dtype``.

    ``-1e9`` for float32/float64; half of the most negative representable number for narrower
    float types (where ``-1e9`` would overflow to ``-inf``).
    """
    return max(-1e9, torch.finfo(dtype).min / 2)


def _check(logits: torch.Tensor, mask: torch.Tensor) -> None:
    """Validate a (logits, mask) pair; raise ValueError naming the problem."""
    if not torch.is_floating_point(logits):
        raise ValueError(f"logits must be a floating point tensor, got dtype {logits.dtype}")
    if logits.dim() < 1:
        raise ValueError("logits must have at least one dimension (the action dimension)")
    if mask.dtype != torch.bool:
        raise ValueError(f"mask must be a bool tensor (True = allowed), got dtype {mask.dtype}")
    if mask.shape != logits.shape:
        raise ValueError(
            f"mask shape {tuple(mask.shape)} does not match logits shape {tuple(logits.shape)}"
        )
    if logits.shape[-1] == 0:
        raise ValueError("logits have an empty action dimension")
    # One host sync per call; it catches envs that produce an all-False mask row.
    if not bool(mask.any(dim=-1).all()):
        bad = (~mask.any(dim=-1)).nonzero()[0].tolist()
        raise ValueError(f"mask has a row with no allowed action (first such row index {bad})")


def masked_logits(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Replace disallowed logits by a large finite negative value.

    Args:
        logits: ``(..., A)`` float.
        mask: ``(..., A)`` bool, True = allowed; every row needs at least one True.

    Returns:
        ``(..., A)`` logits with masked entries set to :func:`mask_fill_value` (gradient to
        those entries is zero).
    """
    _check(logits, mask)
    return logits.masked_fill(~mask, mask_fill_value(logits.dtype))


def _gumbel_noise(like: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """Standard Gumbel(0, 1) noise with the shape, dtype and device of ``like``."""
    u = torch.rand(like.shape, generator=generator, dtype=like.dtype, device=like.device)
    tiny = torch.finfo(like.dtype).tiny
    # Clamp away from 0 and 1 so both logs stay finite.
    u = u.clamp(min=tiny, max=1.0 - torch.finfo(like.dtype).eps)
    return -torch.log(-torch.log(u))


def gumbel_softmax_sample(
    logits: torch.Tensor,
    mask: torch.Tensor,
    tau: float = 1.0,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Soft (relaxed) Gumbel-softmax sample over the allowed actions.

    Args:
        logits: ``(..., A)`` float.
        mask: ``(..., A)`` bool, True = allowed.
        tau: temperature > 0; smaller is closer to one-hot.
        generator: optional ``torch.Generator`` for reproducible noise (must live on the
            logits' device).

    Returns:
        ``(..., A)`` probabilities, exactly 0 on masked actions, rows sum to 1.
    """
    if not tau > 0:
        raise ValueError(f"tau must be > 0, got {tau}")
    z = masked_logits(logits, mask)
    y = F.softmax((z + _gumbel_noise(z, generator)) / tau, dim=-1)
    # exp underflow already gives 0; the where makes it exact regardless of tau.
    return torch.where(mask, y, torch.zeros_like(y))


def gumbel_softmax_st(
    logits: torch.Tensor,
    mask: torch.Tensor,
    tau: float = 1.0,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Straight-through masked Gumbel-softmax sample.

    The forward value is the exact one-hot of the sampled action (``argmax`` of the perturbed,
    masked logits); the backward pass uses the gradient of the soft sample
    (``hard - soft.detach() + soft``), so the critic's gradient reaches the actor's logits.

    Args:
        logits: ``(..., A)`` float.
        mask: ``(..., A)`` bool, True = allowed.
        tau: temperature > 0 of the soft sample used for the gradient.
        generator: optional ``torch.Generator`` for reproducible samples.

    Returns:
        ``(..., A)`` tensor whose values are one-hot (a masked action is never selected) and
        whose gradient is that of :func:`gumbel_softmax_sample`. The action index is
        ``result.argmax(-1)``.
    """
    soft = gumbel_softmax_sample(logits, mask, tau=tau, generator=generator)
    # argmax of the soft sample == argmax of the perturbed masked logits (softmax is monotone).
    index = soft.argmax(dim=-1)
    hard = F.one_hot(index, num_classes=logits.shape[-1]).to(soft.dtype)
    return hard - soft.detach() + soft


def onehot_argmax(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Greedy action as a one-hot, for target actors and evaluation (no gradient through it).

    Args:
        logits: ``(..., A)`` float.
        mask: ``(..., A)`` bool, True = allowed.

    Returns:
        ``(..., A)`` one-hot (dtype of ``logits``) of the best allowed action; ties go to the
        lowest index.
    """
    index = masked_logits(logits, mask).argmax(dim=-1)
    return F.one_hot(index, num_classes=logits.shape[-1]).to(logits.dtype)


def masked_entropy(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Entropy (nats) of the softmax restricted to the allowed actions.

    Args:
        logits: ``(..., A)`` float.
        mask: ``(..., A)`` bool, True = allowed.

    Returns:
        ``(...,)`` entropy, in ``[0, log(number of allowed actions)]``; differentiable.
    """
    z = masked_logits(logits, mask)
    logp = F.log_softmax(z, dim=-1)
    p = logp.exp()
    # Masked terms are 0 * (-1e9): zero them explicitly so no large number reaches the sum.
    terms = torch.where(mask, p * logp, torch.zeros_like(logp))
    return -terms.sum(dim=-1)
