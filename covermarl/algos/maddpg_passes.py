"""MADDPG's network passes: every forward that acting and the update run on the stacked
actor / critic ensembles and the curiosity module, under the ``precision`` autocast.

`MADDPGPasses` is a mixin of `MADDPG` (`covermarl.algos.maddpg`), not a component, like
`MADDPGReplay`: these methods read the learner's networks, generator and settings (declared
below). They live apart so that `maddpg.py` keeps the update reading like its equations
(steps 1-6 of its module docstring); the passes are the "how": one batched pass for all
agents, frozen critics for the actor loss, one curiosity feature pass over ``o`` and ``o'``.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from typing import Any, Protocol

import torch

from covermarl.algos.gumbel import gumbel_softmax_st, onehot_argmax
from covermarl.algos.maddpg_replay import Batch
from covermarl.exploration.curiosity import CuriosityLoss, CuriosityModule
from covermarl.models.ensemble import ActorEnsemble, CriticEnsemble


class _PassConfig(Protocol):
    """What the passes read of `MADDPGConfig` (which lives beside the learner, the module that
    imports this one: naming it here would make an import cycle)."""

    @property
    def target_actions(self) -> str: ...


# (h, c), each (N, k, hidden); None for stateless actors.
AgentHidden = tuple[torch.Tensor, torch.Tensor] | None


class MADDPGPasses:
    """`MADDPG`'s network passes (see the module docstring)."""

    actors: ActorEnsemble
    critics: CriticEnsemble
    target_actors: ActorEnsemble
    target_critics: CriticEnsemble
    curiosity: CuriosityModule | None
    algo: _PassConfig
    device: torch.device
    precision: str
    generator: torch.Generator

    def _amp(self, on: bool = True) -> AbstractContextManager[Any]:
        """bfloat16 autocast for ``precision="bf16"`` (and `on`), else a no-op context."""
        return torch.autocast(
            self.device.type, dtype=torch.bfloat16, enabled=on and self.precision == "bf16"
        )

    def actor_forward(
        self,
        grid: torch.Tensor,
        vector: torch.Tensor,
        hidden: AgentHidden = None,
        target: bool = False,
        amp: bool = True,
    ) -> tuple[torch.Tensor, AgentHidden]:
        """One step of every agent's actor, all agents in one pass.

        grid (N,k,C,z,z), vector (N,k,V), hidden (h, c) each (N,k,H) or None ->
        logits (N,k,A) float32, new hidden (N,k,H) or None. `amp=False`: float32 even with
        ``precision="bf16"`` (acting: a few rows per call, where casting the weights to
        bfloat16 costs more than it saves).
        """
        nets = self.target_actors if target else self.actors
        with self._amp(amp):
            logits, h = nets(grid, vector, hidden)
        return logits.float(), None if h is None else (h[0].float(), h[1].float())

    def actor_sequence(
        self,
        grid: torch.Tensor,
        vector: torch.Tensor,
        first: torch.Tensor,
        hidden0: AgentHidden = None,
        target: bool = False,
    ) -> tuple[torch.Tensor, AgentHidden]:
        """Unroll every agent's actor over a sequence, resetting the state at `first`.

        grid (T,N,k,C,z,z), vector (T,N,k,V), first (T,N) bool, hidden0 (N,k,H) pairs ->
        logits (T,N,k,A), hidden after the last step.
        """
        nets = self.target_actors if target else self.actors
        with self._amp():
            logits, h = nets.forward_sequence(grid, vector, first, hidden0)
        return logits.float(), None if h is None else (h[0].float(), h[1].float())

    def critic_forward(
        self,
        state_grid: torch.Tensor,
        state_vector: torch.Tensor,
        joints: torch.Tensor,
        target: bool = False,
        frozen: bool = False,
    ) -> torch.Tensor:
        """Q of every agent's critic, all critics in one pass.

        state_grid (N,5,H,W), state_vector (N,S), joints (N,k,k*A) (critic i scores
        joints[:, i]) -> Q (N,k) float32. `frozen`: no parameter gradients (the state part
        without any gradient); gradients still reach `joints`.
        """
        nets = self.target_critics if target else self.critics
        with self._amp():
            if frozen:
                with torch.no_grad():
                    enc = nets.encode(state_grid, state_vector, frozen=True)
                q = nets.score(enc, state_vector, joints, frozen=True)
            else:
                q = nets(state_grid, state_vector, joints)
        return q.float()

    def initial_hidden(self, n: int) -> AgentHidden:
        """Zero LSTM state (h, c) each (n, k, H), or None for stateless actors."""
        return self.actors.initial_hidden(n, self.device)

    @torch.no_grad()
    def own_action_q(
        self, state_grid: torch.Tensor, state_vector: torch.Tensor, a_onehot: torch.Tensor
    ) -> torch.Tensor:
        """``Q_i(s, a_i = a, a_-i)`` for every own action ``a``, the other agents' actions
        from `a_onehot` (N,k,A): state_grid (N,5,H,W), state_vector (N,S) -> (N,k,A), no
        gradient. The state is encoded once; the A joint actions are scored in one pass."""
        n, k, a_dim = a_onehot.shape
        with self._amp():
            enc = self.critics.encode(state_grid, state_vector, frozen=True)  # (G,N,H1)
            own = torch.eye(a_dim, dtype=a_onehot.dtype, device=a_onehot.device)  # (a, A)
            eye = torch.eye(k, dtype=torch.bool, device=a_onehot.device)[None, None, :, :, None]
            joints = torch.where(eye, own[:, None, None, None], a_onehot[None, :, None])
            q = self.critics.score(  # rows ordered (a, N)
                enc.repeat(1, a_dim, 1),
                state_vector.repeat(a_dim, 1),
                joints.reshape(a_dim * n, k, k * a_dim),
                frozen=True,
            )
        return q.float().view(a_dim, n, k).permute(1, 2, 0)

    def target_action(self, logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """One-hot target actions ``(..., A)`` from target-actor logits and next masks:
        the masked argmax, or with ``algo.target_actions == "sample"`` a sample of the masked
        softmax (Gumbel-max with the learner's generator; the argmax draws nothing)."""
        if self.algo.target_actions == "sample":
            return gumbel_softmax_st(logits, mask, 1.0, self.generator).detach()
        return onehot_argmax(logits, mask)

    # ------------------------------------------------------------------ the update
    def _curiosity_pass(self, b: Batch, s: int) -> tuple[torch.Tensor, CuriosityLoss] | None:
        """Intrinsic reward ``(N, k)`` and the curiosity loss of the loss-carrying steps, from
        one feature pass over ``o`` and ``o'``.

        In a sequence window ``o'_t == o_{t+1}`` except across an episode start or a replay
        seam; those rows are found by comparing the stored observations, and only they get
        their own feature pass (on CPU; on other devices every ``o'`` is encoded, which
        avoids a host sync).
        """
        assert self.curiosity is not None
        grid, vector = b.grid[s:], b.vector[s:]  # (T',B,k,...)
        nxt_grid, nxt_vector = b.next_grid[s:], b.next_vector[s:]
        tl, bsz, k = grid.shape[:3]
        rows = tl * bsz * k
        next_from = None
        if tl > 1 and self.device.type == "cpu":
            same = (nxt_grid[:-1] == grid[1:]).flatten(3).all(-1)
            same &= (nxt_vector[:-1] == vector[1:]).all(-1)  # (T'-1,B,k)
            succ = torch.arange(bsz * k, rows, device=self.device).view(tl - 1, bsz, k)
            next_from = torch.full((tl, bsz, k), -1, dtype=torch.int64, device=self.device)
            next_from[:-1] = torch.where(same, succ, -1)
            next_from = next_from.reshape(rows)

        def flat(x: torch.Tensor) -> torch.Tensor:
            return x.reshape(rows, *x.shape[3:])

        with self._amp():
            r_int, closs = self.curiosity.reward_and_loss(
                flat(grid), flat(vector), flat(b.action[s:]), flat(nxt_grid), flat(nxt_vector),
                next_from=next_from,
            )  # fmt: skip
        return r_int.float().view(tl * bsz, k), closs
