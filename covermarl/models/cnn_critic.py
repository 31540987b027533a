"""ETR centralised critic (paper section 5.2): CNN over the global state grid, FC 256-128-64.

Architecture, for a state grid ``(5, H, W)``, state vector ``(S,)`` and k agents::

    state_grid --scale--> Conv(5->16, 3x3, s1, p1) ReLU -> Conv(16->32, 3x3, s2, p1) ReLU
        -> AdaptiveAvgPool to at most (pool_cap x pool_cap) -> flatten
    [flat, state_vector, joint one-hot action (k*A), agent one-hot]
        -> Linear(256) ReLU -> Linear(128) ReLU -> Linear(64) ReLU -> Linear(1) = Q

The stride-2 second conv halves each side (``ceil(H/2) x ceil(W/2)``) and the adaptive pool caps
it at ``pool_cap`` (8) per side, so the first FC layer stays small: 32*5*5 = 800 inputs for
10x10, 32*8*8 = 2048 for 20x20 (instead of 12 800 at full resolution), 32*4*7 = 896 for 7x13.
The state vector's first entry is the coverage fraction — the paper's "coverage progress
tensor" — and enters the FC layers directly, next to the CNN features.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from covermarl.models.mlp import (
    AgentId,
    CriticNet,
    agent_one_hot,
    check_joint_action,
    check_state,
    make_mlp,
    normalise_state_grid,
)

__all__ = ["CNNCritic"]


class CNNCritic(CriticNet):
    """Convolutional centralised critic ``Q(s, a_1..a_k)``.

    Args (keyword-only):
        state_channels: channels of the state grid; must be 5 (the layout of
            ``docs/interfaces.md``, which the input scaling relies on).
        height, width: H, W of the map (any size >= 1, square or not).
        state_vector_dim: S = 2 + 3k.
        n_agents: k.
        n_actions: A.
        n_agent_ids: size of the agent one-hot input (0 = one critic per agent, no id).
        conv_channels: filters of the two conv layers.
        fc: widths of the FC layers.
        pool_cap: largest pooled side length.
    """

    def __init__(
        self,
        *,
        state_channels: int = 5,
        height: int,
        width: int,
        state_vector_dim: int,
        n_agents: int,
        n_actions: int = 5,
        n_agent_ids: int = 0,
        conv_channels: tuple[int, int] = (16, 32),
        fc: Sequence[int] = (256, 128, 64),
        pool_cap: int = 8,
    ) -> None:
        super().__init__()
        if state_channels != 5:
            raise ValueError(
                f"state_channels must be 5 (see docs/interfaces.md), got {state_channels}"
            )
        if height < 1 or width < 1 or pool_cap < 1:
            raise ValueError(
                f"need height, width, pool_cap >= 1; got {height}, {width}, {pool_cap}"
            )
        if state_vector_dim < 0 or n_agents <= 0 or n_actions <= 0 or n_agent_ids < 0:
            raise ValueError(
                f"need state_vector_dim >= 0, n_agents > 0, n_actions > 0, n_agent_ids >= 0; "
                f"got {state_vector_dim}, {n_agents}, {n_actions}, {n_agent_ids}"
            )
        self.state_shape = (state_channels, height, width)
        self.state_vector_dim = state_vector_dim
        self.n_agents = n_agents
        self.n_actions = n_actions
        self.n_agent_ids = n_agent_ids
        c1, c2 = conv_channels
        # Output side of a 3x3, stride-2, padding-1 conv is ceil(side / 2).
        ph = min((height + 1) // 2, pool_cap)
        pw = min((width + 1) // 2, pool_cap)
        self.pooled_shape = (ph, pw)
        self.conv = nn.Sequential(
            nn.Conv2d(state_channels, c1, kernel_size=3, stride=1, padding=1),
            nn.ReLU(),
            nn.Conv2d(c1, c2, kernel_size=3, stride=2, padding=1),
            nn.ReLU(),
            nn.AdaptiveAvgPool2d((ph, pw)),
            nn.Flatten(),
        )
        in_dim = c2 * ph * pw + state_vector_dim + n_agents * n_actions + n_agent_ids
        self.net = make_mlp(in_dim, fc, 1)

    def forward(
        self,
        state_grid: torch.Tensor,
        state_vector: torch.Tensor,
        joint_action: torch.Tensor,
        agent_id: AgentId = None,
    ) -> torch.Tensor:
        """Q-value of a joint action.

        Args:
            state_grid: ``(B, 5, H, W)`` raw uint8 (or float with the same values).
            state_vector: ``(B, S)`` float.
            joint_action: ``(B, k, A)`` or ``(B, k*A)`` float one-hot (or straight-through
                sample).
            agent_id: int or ``(B,)`` int64, required iff ``n_agent_ids > 0``.

        Returns:
            ``(B, 1)`` Q-values.
        """
        check_state(state_grid, state_vector, self.state_shape, self.state_vector_dim)
        b = state_grid.shape[0]
        act = check_joint_action(joint_action, b, self.n_agents, self.n_actions)
        feats = self.conv(normalise_state_grid(state_grid, self.n_agents))
        parts = [feats, state_vector.to(torch.float32), act]
        ids = agent_one_hot(agent_id, self.n_agent_ids, b, state_grid.device)
        if ids is not None:
            parts.append(ids)
        q: torch.Tensor = self.net(torch.cat(parts, dim=1))
        return q
