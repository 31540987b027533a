"""Greedy nearest-uncovered-cell planner (centralized).

Knowledge: the full map. Each step it reads the true static obstacles (`world.static`), the
shared visitation map (`world.visits`), every agent's position and battery state, and the
current cells of the dynamic obstacles (`world.dyn_pos`); not their future moves.

Each step: the uncovered free cells (V_tot = 0) are the targets; agents are matched to targets
by repeatedly taking the shortest (agent, target) BFS distance among unmatched agents and
unclaimed targets (no two agents chase one cell while another is left; an agent blocked on the
previous step measures around dynamic obstacles and agents, so it turns to targets it can
reach); then each agent takes
one step along a shortest path, around cells held by dynamic obstacles and other agents (see
`covermarl.planners._grid.plan_moves`, which also predicts the core's conflict rules so the
agents never collide with each other). Agents whose battery is empty stay as obstacles and are
routed around. With every cell covered the agents NoOp.
"""

from __future__ import annotations

import numpy as np

from covermarl.env.config import EnvConfig
from covermarl.env.types import Observation, World
from covermarl.planners._grid import (
    BatchPlanner,
    Distances,
    agent_cells,
    detour_rows,
    dynamic_cells,
    match_targets,
    plan_moves,
)


class GreedyPlanner(BatchPlanner):
    """Centralized greedy coverage: nearest uncovered cell per agent, de-conflicted targets,
    one BFS step per agent per step (see the module docstring)."""

    name = "greedy"

    def __init__(self, env_config: EnvConfig, seed: int = 0) -> None:
        super().__init__(env_config, seed)
        self._dists: list[Distances] = []
        self._stuck = np.zeros((0, env_config.n_agents), dtype=np.int64)
        self._hold = np.zeros((0, env_config.n_agents), dtype=np.int64)  # back-off steps left

    def _resize(self, num_envs: int) -> None:
        super()._resize(num_envs)
        rows = 4 * self.config.n_agents + 16  # the agents' and their targets' rows, and spare
        self._dists = [Distances(max_rows=rows) for _ in range(num_envs)]
        self._stuck = np.zeros((num_envs, self.config.n_agents), dtype=np.int64)
        self._hold = np.zeros((num_envs, self.config.n_agents), dtype=np.int64)

    def _reset_env(self, e: int, obs: Observation, world: World) -> None:
        self._stuck[e] = 0
        self._hold[e] = 0  # the distance rows notice a new map by themselves

    # --- what the planner knows (frontier overrides these) ------------------------------
    def _passable(self, e: int, world: World) -> np.ndarray:
        """(H,W) bool cells the planner may route through: free cells without an agent whose
        battery is empty (such an agent stays where it is for good)."""
        passable = ~world.static[e]
        dead = ~world.alive[e]
        passable[world.agent_pos[e, dead, 0], world.agent_pos[e, dead, 1]] = False
        return passable

    def _targets(self, e: int, world: World, passable: np.ndarray) -> np.ndarray:
        """(N,) bool candidate target cells: free and uncovered."""
        return passable.ravel() & (world.visits[e].ravel() == 0)

    def _dynamic(self, e: int, world: World) -> np.ndarray:
        """(N,) bool cells of the dynamic obstacles the planner knows about."""
        return dynamic_cells(world, e)

    def _assign(
        self, dist: Distances, sources: np.ndarray, cand: np.ndarray, fixed: dict[int, np.ndarray]
    ) -> np.ndarray:
        """(k,) int64 index into `cand` per agent at `sources` (k,) (-1 none); `fixed`
        holds the distance rows of agents that measure around obstacles."""
        return match_targets(dist, sources, cand, fixed)

    # --- one env -------------------------------------------------------------------------
    def _act_env(self, e: int, obs: Observation, world: World) -> np.ndarray:
        passable = self._passable(e, world)
        dist = self._dists[e]
        dist.set_map(passable)
        pos = agent_cells(world, e)
        dyn = self._dynamic(e, world)
        targets_mask = self._targets(e, world, passable)
        # a cell under a dynamic obstacle cannot be entered now; it is a target again once
        # the obstacle moves off (agents with nothing to chase give obstacles room meanwhile)
        cand = np.flatnonzero(targets_mask & ~dyn)
        k = len(pos)
        targets = np.full(k, -1, dtype=np.int64)
        active = np.flatnonzero(world.alive[e] & obs.mask[e, :, :4].any(-1))
        if cand.size and active.size:
            # an agent blocked last step picks among targets it can reach around the others
            blocked = np.flatnonzero(self._stuck[e, active] > 0)
            rows = detour_rows(dist, passable, dyn, pos, active[blocked])
            fixed = {int(b): rows[j] for j, b in enumerate(blocked)}
            pick = self._assign(dist, pos[active], cand, fixed)
            targets[active] = np.where(pick >= 0, cand[pick], -1)
        visits = world.visits[e].ravel()
        return plan_moves(
            dist, self.neighbours, passable, pos, targets, obs.mask[e], dyn, visits,
            self._stuck[e], self.rng, self._hold[e],
        )  # fmt: skip
