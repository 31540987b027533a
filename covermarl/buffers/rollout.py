"""On-policy rollout storage: T steps x E envs x k agents, filled one batched step at a time.

Preallocated NumPy arrays in compact dtypes (grids uint8, actions uint8, masks and flags
bool, the rest float32). `add_step` / `add_result` copy a whole `Observation` /
`StepResult` of E envs with a handful of slice assignments: no Python loop over envs or
agents. Shapes (T = `length`, E = `num_envs`, k = `n_agents`)::

    grid (T,E,k,C,z,z) u8      vector (T,E,k,V+M) f32    mask (T,E,k,A) bool
    state_grid (T,E,5,H,W) u8  state_vector (T,E,S) f32  first (T,E) bool
    action (T,E,k) u8          logp, value (T,E,k) f32   hidden (T,E,k,Hd) f32 (recurrent)
    reward (T,E,k) f32         terminated, truncated (T,E) bool
    boot_value (T,E,k) f32     V(final_obs) of truncated steps (0 elsewhere)
    last_value (E,k) f32       V of the observation after the last step
    last_grid, last_vector     that observation's local part (for curiosity's o_{t+1})

`vector` is `covermarl.env.types.learner_vector` of each observation: the env's vector,
then the M = 2 G G floats of the flattened coverage map with `env.coverage_map` = G (M = 0,
the plain vector, when off).

`final_obs` keeps, per step, (done env indices, their final local grid and vector): the true
o_{t+1} of the steps that ended an episode (auto-reset replaced it in the next slot).
"""

from __future__ import annotations

import numpy as np

from covermarl.env.types import Observation, StepResult, learner_vector

__all__ = ["RolloutBuffer"]


class RolloutBuffer:
    """Fixed-size on-policy storage (see the module docstring for the arrays).

    Args:
        length: T steps per rollout.
        num_envs: E.
        n_agents: k.
        grid_shape: ``(C, z, z)`` of the local grid.
        vector_dim: V + M, the width of `learner_vector` (`ObsDims.learner_vector_dim`).
        state_shape: ``(5, H, W)``.
        state_vector_dim: S.
        n_actions: A.
        hidden_size: width of a recurrent actor's state (0 = not recurrent, no array).
        keep_final_obs: keep the final local observations of finished episodes.
    """

    def __init__(
        self,
        length: int,
        num_envs: int,
        n_agents: int,
        grid_shape: tuple[int, int, int],
        vector_dim: int,
        state_shape: tuple[int, int, int],
        state_vector_dim: int,
        n_actions: int = 5,
        hidden_size: int = 0,
        keep_final_obs: bool = False,
    ) -> None:
        if length < 1 or num_envs < 1 or n_agents < 1:
            raise ValueError(
                f"length, num_envs and n_agents must be >= 1, got {length}, {num_envs}, {n_agents}"
            )
        t, e, k = length, num_envs, n_agents
        self.length, self.num_envs, self.n_agents = t, e, k
        self.grid = np.zeros((t, e, k, *grid_shape), dtype=np.uint8)
        self.vector = np.zeros((t, e, k, vector_dim), dtype=np.float32)
        self.mask = np.zeros((t, e, k, n_actions), dtype=bool)
        self.state_grid = np.zeros((t, e, *state_shape), dtype=np.uint8)
        self.state_vector = np.zeros((t, e, state_vector_dim), dtype=np.float32)
        self.first = np.zeros((t, e), dtype=bool)
        self.action = np.zeros((t, e, k), dtype=np.uint8)
        self.logp = np.zeros((t, e, k), dtype=np.float32)
        self.value = np.zeros((t, e, k), dtype=np.float32)
        self.hidden = (
            np.zeros((t, e, k, hidden_size), dtype=np.float32) if hidden_size > 0 else None
        )
        self.reward = np.zeros((t, e, k), dtype=np.float32)
        self.terminated = np.zeros((t, e), dtype=bool)
        self.truncated = np.zeros((t, e), dtype=bool)
        self.boot_value = np.zeros((t, e, k), dtype=np.float32)
        self.last_value = np.zeros((e, k), dtype=np.float32)
        self.last_grid = np.zeros((e, k, *grid_shape), dtype=np.uint8)
        self.last_vector = np.zeros((e, k, vector_dim), dtype=np.float32)
        self.keep_final_obs = keep_final_obs
        self.final_obs: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.pos = 0

    @property
    def full(self) -> bool:
        """True once `length` steps were added since the last `clear`."""
        return self.pos == self.length

    @property
    def nbytes(self) -> int:
        """Bytes held by the preallocated arrays."""
        return sum(v.nbytes for v in vars(self).values() if isinstance(v, np.ndarray))

    def clear(self) -> None:
        """Start a new rollout (arrays are overwritten, not reallocated)."""
        self.pos = 0
        self.final_obs.clear()

    def add_step(
        self,
        obs: Observation,
        action: np.ndarray,
        logp: np.ndarray,
        value: np.ndarray,
        hidden: np.ndarray | None = None,
    ) -> None:
        """Store what the policy saw and did at step `pos` (all arrays for the E envs).

        ``hidden (E,k,Hd)`` is the actor state *before* this step (before its reset where
        ``obs.first``), which chunked BPTT starts from.
        """
        if self.pos >= self.length:
            raise IndexError(f"rollout is full ({self.length} steps); call clear() first")
        t = self.pos
        self.grid[t] = obs.grid
        self.vector[t] = learner_vector(obs)
        self.mask[t] = obs.mask
        self.state_grid[t] = obs.state_grid
        self.state_vector[t] = obs.state_vector
        self.first[t] = obs.first
        self.action[t] = action
        self.logp[t] = logp
        self.value[t] = value
        if self.hidden is not None:
            if hidden is None:
                raise ValueError("a recurrent rollout needs the hidden state of every step")
            self.hidden[t] = hidden

    def add_result(self, res: StepResult, boot_value: np.ndarray | None = None) -> None:
        """Store the outcome of step `pos` and advance.

        ``boot_value (D,k)``: V(final_obs) of the envs `res.done_idx` (only read where the
        episode was truncated).
        """
        t = self.pos
        self.reward[t] = res.reward
        self.terminated[t] = res.terminated
        self.truncated[t] = res.truncated
        self.boot_value[t] = 0.0
        if res.done_idx.size:
            if boot_value is not None:
                self.boot_value[t, res.done_idx] = boot_value
            if self.keep_final_obs:
                fin = res.final_obs
                self.final_obs.append(
                    (res.done_idx.copy(), fin.grid.copy(), learner_vector(fin).copy())
                )
        elif self.keep_final_obs:
            self.final_obs.append(
                (res.done_idx, self.grid[0, :0], self.vector[0, :0])  # nothing ended
            )
        self.pos += 1

    def finish(self, obs: Observation, last_value: np.ndarray) -> None:
        """Record the observation after the last step and its value ``(E,k)``."""
        if not self.full:
            raise ValueError(f"rollout has {self.pos} of {self.length} steps")
        self.last_value[:] = last_value
        self.last_grid[:] = obs.grid
        self.last_vector[:] = learner_vector(obs)

    def next_local_obs(self) -> tuple[np.ndarray, np.ndarray]:
        """The true o_{t+1} of every step: ``grid (T,E,k,C,z,z)``, ``vector (T,E,k,V+M)``.

        The next slot's observation, the final one where an episode ended (needs
        ``keep_final_obs``).
        """
        if not self.keep_final_obs:
            raise ValueError("the buffer was built with keep_final_obs=False")
        grid = np.concatenate([self.grid[1:], self.last_grid[None]], axis=0)
        vector = np.concatenate([self.vector[1:], self.last_vector[None]], axis=0)
        for t, (idx, g, v) in enumerate(self.final_obs):
            if idx.size:
                grid[t, idx] = g
                vector[t, idx] = v
        return grid, vector
