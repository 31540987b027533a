"""Curiosity-based intrinsic reward (paper sections 4.2 and 5.2).

Networks, for an agent's local observation ``o = (grid (C, z, z), vector (V,))``::

    f_psi (features):  grid --scale--> Conv(C->16, 3x3, p1) ReLU -> Conv(16->32, 3x3, p1) ReLU
                       -> flatten, concat vector -> Linear(embed_dim) -> L2-normalise = phi(o)
    forward model:     [phi(o_t), one-hot a_t] -> Linear(64) ReLU -> Linear(32) ReLU
                       -> Linear(embed_dim) = phi_hat(o_{t+1})
    inverse head:      [phi(o_t), phi(o_{t+1})] -> Linear(64) ReLU -> Linear(A) = logits of a_t

Intrinsic reward (paper eq.): ``r = ||phi(o_{t+1}) - phi_hat(o_{t+1})||^2``.

Why the inverse head and the normalisation. Trained on the forward error alone, ``f_psi``
collapses to a constant (forward error 0, no reward), or can grow without bound. Here:

* the forward loss trains only the forward model: both its input ``phi(o_t)`` and its target
  ``phi(o_{t+1})`` are detached, so it cannot move ``phi`` to make prediction trivial;
* ``phi`` is trained by the inverse-dynamics loss (cross-entropy of ``a_t`` predicted from
  ``phi(o_t), phi(o_{t+1})``, Pathak et al. 2017, ICM), which needs features that tell actions
  apart, so constant features are penalised;
* features are L2-normalised (``||phi|| = 1``, optional), which bounds the reward to ``[0, 4]``.

``loss = forward_loss + inverse_weight * inverse_loss``. Optionally the reward is divided by a
running standard deviation (:class:`RunningMeanStd`) so its scale stays steady as the forward
model improves; it is not mean-centred, so the bonus stays >= 0. The optimiser (Adam, lr 1e-3
in the paper) and ``alpha_curiosity`` are the learner's business.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from covermarl.config_io import validate
from covermarl.models.mlp import check_obs, normalise_obs_grid

__all__ = ["CuriosityConfig", "CuriosityLoss", "CuriosityModule", "RunningMeanStd"]


@dataclass(frozen=True)
class CuriosityConfig:
    """Curiosity-based intrinsic reward (paper sections 4.2 and 5.2)."""

    enabled: bool = False
    """Train the curiosity module and add its reward to the replayed rewards."""
    alpha_curiosity: float = 0.1
    """Weight in R_total = R_k + alpha_curiosity * R_curiosity, in [0, 1]."""
    lr: float = 1e-3
    """Adam learning rate of the curiosity module."""
    embed_dim: int = 64
    """Size of the feature embedding phi."""
    inverse_weight: float = 1.0
    """Weight of the inverse-dynamics loss that keeps phi from collapsing."""
    normalise_features: bool = True
    """L2-normalise phi (bounds R_curiosity to [0, 4])."""
    normalise_reward: bool = False
    """Divide R_curiosity by its running standard deviation."""

    def __post_init__(self) -> None:
        validate(
            self,
            "curiosity",
            {
                "alpha_curiosity": "[0, 1]",
                "lr": "> 0",
                "embed_dim": ">= 1",
                "inverse_weight": ">= 0",
            },
        )


class CuriosityLoss(NamedTuple):
    """Scalar losses of one curiosity update (``total`` is what to backpropagate)."""

    total: torch.Tensor
    forward: torch.Tensor
    inverse: torch.Tensor


class RunningMeanStd(nn.Module):
    """Running mean and variance of a scalar stream (parallel/Chan update), kept as buffers.

    The statistics are float64 buffers, so they are saved with ``state_dict``.
    """

    mean: torch.Tensor
    var: torch.Tensor
    count: torch.Tensor

    def __init__(self, eps: float = 1e-8) -> None:
        super().__init__()
        self.eps = eps
        self.register_buffer("mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("var", torch.ones((), dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold a batch ``x (N,)`` of values into the statistics."""
        x = x.detach().to(torch.float64).reshape(-1)
        n = x.numel()
        if n == 0:
            return
        b_mean = x.mean()
        b_var = x.var(unbiased=False)
        total = self.count + n
        delta = b_mean - self.mean
        m2 = self.var * self.count + b_var * n + delta**2 * self.count * n / total
        self.mean.copy_(self.mean + delta * n / total)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    @property
    def std(self) -> torch.Tensor:
        """Running standard deviation (float64 scalar), ``sqrt(var + eps)``."""
        return torch.sqrt(self.var + self.eps)


class CuriosityModule(nn.Module):
    """ICM-style curiosity over one agent's local observation.

    Args:
        grid_channels: C of the local grid (1 PIL, 3 ETR).
        window: z.
        vector_dim: V.
        n_actions: A.
        embed_dim: size of phi (64 in the paper).
        inverse_weight: weight of the inverse-dynamics loss in :meth:`loss`.
        normalise_features: L2-normalise phi (bounds the reward to [0, 4]).
        normalise_reward: divide :meth:`intrinsic_reward` by a running std.
    """

    def __init__(
        self,
        grid_channels: int,
        window: int,
        vector_dim: int,
        n_actions: int = 5,
        embed_dim: int = 64,
        inverse_weight: float = 1.0,
        normalise_features: bool = True,
        normalise_reward: bool = False,
    ) -> None:
        super().__init__()
        if grid_channels not in (1, 3) or window < 1 or vector_dim < 0:
            raise ValueError(
                f"need grid_channels in (1, 3), window >= 1, vector_dim >= 0; got "
                f"{grid_channels}, {window}, {vector_dim}"
            )
        if n_actions <= 0 or embed_dim <= 0 or inverse_weight < 0:
            raise ValueError(
                f"need n_actions > 0, embed_dim > 0, inverse_weight >= 0; got {n_actions}, "
                f"{embed_dim}, {inverse_weight}"
            )
        self.grid_shape = (grid_channels, window, window)
        self.vector_dim = vector_dim
        self.n_actions = n_actions
        self.embed_dim = embed_dim
        self.inverse_weight = inverse_weight
        self.normalise_features = normalise_features
        self.normalise_reward = normalise_reward
        self.conv = nn.Sequential(
            nn.Conv2d(grid_channels, 16, kernel_size=3, stride=1, padding=1),
            nn.ReLU(),
            nn.Conv2d(16, 32, kernel_size=3, stride=1, padding=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        self.embed = nn.Linear(32 * window * window + vector_dim, embed_dim)
        self.forward_model = nn.Sequential(
            nn.Linear(embed_dim + n_actions, 64),
            nn.ReLU(),
            nn.Linear(64, 32),
            nn.ReLU(),
            nn.Linear(32, embed_dim),
        )
        self.inverse_model = nn.Sequential(
            nn.Linear(2 * embed_dim, 64), nn.ReLU(), nn.Linear(64, n_actions)
        )
        self.reward_stats = RunningMeanStd()

    # ------------------------------------------------------------------ pieces
    def features(self, grid: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
        """phi(o): ``grid (B,C,z,z)`` raw codes, ``vector (B,V)`` -> ``(B, embed_dim)``."""
        check_obs(grid, vector, self.grid_shape, self.vector_dim)
        # channels_last: oneDNN's fast layout; the embedding is applied to the conv features
        # and the vector separately (same as on their concatenation, without copying it)
        x = normalise_obs_grid(grid).contiguous(memory_format=torch.channels_last)
        feats = self.conv(x)
        w, n_conv = self.embed.weight, feats.shape[1]
        phi: torch.Tensor = torch.addmm(self.embed.bias, feats, w[:, :n_conv].t())
        phi = torch.addmm(phi, vector.to(phi.dtype), w[:, n_conv:].t())
        if self.normalise_features:
            phi = F.normalize(phi, dim=1)
        return phi

    def _action_one_hot(self, action: torch.Tensor, batch: int) -> torch.Tensor:
        """``action (B,)`` int64 -> ``(B, A)`` float32; ValueError on bad shape or range."""
        if action.shape != (batch,) or action.dtype.is_floating_point or action.dtype == torch.bool:
            raise ValueError(
                f"action must be an integer tensor of shape ({batch},), got shape "
                f"{tuple(action.shape)} dtype {action.dtype}"
            )
        if bool(((action < 0) | (action >= self.n_actions)).any()):
            raise ValueError(f"action out of range [0, {self.n_actions})")
        return F.one_hot(action.to(torch.int64), self.n_actions).to(torch.float32)

    def _errors(
        self,
        grid: torch.Tensor,
        vector: torch.Tensor,
        action: torch.Tensor,
        next_grid: torch.Tensor,
        next_vector: torch.Tensor,
        next_from: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Per-sample forward error ``(B,)``, inverse logits ``(B,A)``, action index ``(B,)``.

        ``next_from``: see :meth:`reward_and_loss` (rows whose ``o'`` is another row's ``o``).
        """
        b = grid.shape[0] if grid.dim() > 0 else 0
        _check_next_shapes(grid, vector, next_grid, next_vector)
        a = self._action_one_hot(action, b)
        if next_from is None:
            phi_all = self.features(torch.cat([grid, next_grid]), torch.cat([vector, next_vector]))
            phi, phi_next = phi_all[:b], phi_all[b:]
        else:
            if next_from.shape != (b,):
                raise ValueError(f"next_from must be ({b},), got {tuple(next_from.shape)}")
            own = (next_from < 0).nonzero().squeeze(1)  # rows whose o' is encoded
            phi_all = self.features(
                torch.cat([grid, next_grid[own]]), torch.cat([vector, next_vector[own]])
            )
            idx = next_from.clone()
            idx[own] = b + torch.arange(own.numel(), device=idx.device)
            phi, phi_next = phi_all[:b], phi_all[idx]
        # Detached: the forward loss trains the forward model only (see module docstring).
        pred = self.forward_model(torch.cat([phi.detach(), a], dim=1))
        err = (phi_next.detach() - pred).pow(2).sum(dim=1)
        inv_logits = self.inverse_model(torch.cat([phi, phi_next], dim=1))
        return err, inv_logits, action.to(torch.int64)

    # ------------------------------------------------------------------ API
    def forward(
        self,
        grid: torch.Tensor,
        vector: torch.Tensor,
        action: torch.Tensor,
        next_grid: torch.Tensor,
        next_vector: torch.Tensor,
    ) -> CuriosityLoss:
        """Same as :meth:`loss`."""
        return self.loss(grid, vector, action, next_grid, next_vector)

    def loss(
        self,
        grid: torch.Tensor,
        vector: torch.Tensor,
        action: torch.Tensor,
        next_grid: torch.Tensor,
        next_vector: torch.Tensor,
    ) -> CuriosityLoss:
        """Training losses on a batch of transitions.

        Args:
            grid, next_grid: ``(B, C, z, z)`` raw codes of ``o_t`` and ``o_{t+1}``.
            vector, next_vector: ``(B, V)``.
            action: ``(B,)`` int64 action ``a_t``.

        Returns:
            :class:`CuriosityLoss` with ``forward`` = mean squared-norm prediction error,
            ``inverse`` = mean cross-entropy, ``total = forward + inverse_weight * inverse``.
        """
        err, inv_logits, a = self._errors(grid, vector, action, next_grid, next_vector)
        fwd = err.mean()
        inv = F.cross_entropy(inv_logits, a)
        return CuriosityLoss(total=fwd + self.inverse_weight * inv, forward=fwd, inverse=inv)

    def reward_and_loss(
        self,
        grid: torch.Tensor,
        vector: torch.Tensor,
        action: torch.Tensor,
        next_grid: torch.Tensor,
        next_vector: torch.Tensor,
        next_from: torch.Tensor | None = None,
        update_stats: bool = True,
    ) -> tuple[torch.Tensor, CuriosityLoss]:
        """:meth:`intrinsic_reward` and :meth:`loss` of one batch from one feature pass.

        The features of ``o`` and ``o'`` are computed together (one convolution call); the
        reward is the detached forward error of the same pass (equal to
        :meth:`intrinsic_reward` before the module is stepped).

        Args:
            grid, vector, action, next_grid, next_vector: as in :meth:`loss`, ``B`` rows.
            next_from: optional ``(B,)`` int64; where ``>= 0``, row b's next observation is
                the observation of row ``next_from[b]`` and is not encoded again.
            update_stats: fold the raw errors into the running reward statistics.

        Returns:
            reward ``(B,)`` (no gradient) and the :class:`CuriosityLoss`.
        """
        err, inv_logits, a = self._errors(grid, vector, action, next_grid, next_vector, next_from)
        fwd = err.mean()
        inv = F.cross_entropy(inv_logits.float(), a)
        loss = CuriosityLoss(total=fwd + self.inverse_weight * inv, forward=fwd, inverse=inv)
        reward = err.detach().float()
        if self.normalise_reward:
            if update_stats:
                self.reward_stats.update(reward)
            reward = (reward / self.reward_stats.std.to(reward.dtype)).to(torch.float32)
        return reward, loss

    @torch.no_grad()
    def intrinsic_reward(
        self,
        grid: torch.Tensor,
        vector: torch.Tensor,
        action: torch.Tensor,
        next_grid: torch.Tensor,
        next_vector: torch.Tensor,
        update_stats: bool = True,
    ) -> torch.Tensor:
        """``||phi(o_{t+1}) - phi_hat(o_{t+1})||^2`` per sample, ``(B,)`` float32, no gradient.

        With ``normalise_reward`` the raw errors first update the running statistics (when
        ``update_stats``) and the result is divided by the running std.
        """
        err, _, _ = self._errors(grid, vector, action, next_grid, next_vector)
        if not self.normalise_reward:
            return err
        if update_stats:
            self.reward_stats.update(err)
        return (err / self.reward_stats.std.to(err.dtype)).to(torch.float32)


def _check_next_shapes(
    grid: torch.Tensor, vector: torch.Tensor, next_grid: torch.Tensor, next_vector: torch.Tensor
) -> None:
    """ValueError unless the next observation has the shapes of the current one."""
    if next_grid.shape != grid.shape or next_vector.shape != vector.shape:
        raise ValueError(
            f"next_grid/next_vector shapes {tuple(next_grid.shape)}, "
            f"{tuple(next_vector.shape)} must equal grid/vector shapes "
            f"{tuple(grid.shape)}, {tuple(vector.shape)}"
        )
