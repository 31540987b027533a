"""Cooperative frontier planner (Yamauchi 1997; coordination as in Burgard et al. 2005).

Knowledge: only what the team has sensed. The planner accumulates, per env, a `known` map of
every cell that has been inside some agent's z x z window (z = `EnvConfig.window`); static
obstacles are known once seen, unknown cells are assumed traversable. It also uses the shared
visitation map on known cells (`world.visits`), the agents' shared positions and battery state,
and the dynamic obstacles currently inside some agent's window. It never reads unseen parts of
`world.static`.

Frontier targets: known free cells that are uncovered (V_tot = 0) or border an unknown cell.
Agents are matched to targets Burgard-style: repeatedly the (agent, target) pair of least cost
is fixed, where cost = BFS distance on the known map + `spread_weight` * max(0, `spread_radius`
- distance to each target already taken), so agents fan out instead of following each other.
Motion and conflict avoidance are those of `covermarl.planners.greedy`.
"""

from __future__ import annotations

import numpy as np

from covermarl.env.config import EnvConfig
from covermarl.env.types import Observation, World
from covermarl.planners._grid import (
    Distances,
    check_int_option,
    check_number_option,
    dilate_unknown,
    dynamic_cells,
    match_targets,
)
from covermarl.planners.greedy import GreedyPlanner


class FrontierPlanner(GreedyPlanner):
    """Cooperative frontier exploration and coverage on the sensed map (see the module
    docstring). spread_radius: BFS radius (cells) of the discount around taken targets
    (default: half the window); spread_weight: discount per cell of overlap."""

    name = "frontier"

    def __init__(
        self,
        env_config: EnvConfig,
        seed: int = 0,
        spread_radius: int | None = None,
        spread_weight: float = 1.0,
    ) -> None:
        super().__init__(env_config, seed)
        r = env_config.window // 2 if spread_radius is None else spread_radius
        self.spread_radius = check_int_option("spread_radius", r, 0)
        self.spread_weight = check_number_option("spread_weight", spread_weight, 0.0)
        h, w = env_config.height, env_config.width
        self._known = np.zeros((0, h, w), dtype=bool)

    def _resize(self, num_envs: int) -> None:
        super()._resize(num_envs)
        self._known = np.zeros((num_envs, self.config.height, self.config.width), dtype=bool)

    def _reset_env(self, e: int, obs: Observation, world: World) -> None:
        super()._reset_env(e, obs, world)
        self._known[e] = False

    def known(self, e: int) -> np.ndarray:
        """(H,W) bool copy of the cells env e's team has sensed this episode."""
        return self._known[e].copy()

    def _sense(self, e: int, world: World) -> None:
        """Mark every agent's current window as known."""
        p = self.config.window // 2
        h, w = self.config.height, self.config.width
        for r, c in world.agent_pos[e]:
            self._known[e, max(r - p, 0) : min(r + p + 1, h), max(c - p, 0) : min(c + p + 1, w)] = (
                True
            )

    def _passable(self, e: int, world: World) -> np.ndarray:
        self._sense(e, world)  # first of the knowledge hooks called each step
        passable = ~(self._known[e] & world.static[e])  # unknown cells: assumed free
        dead = ~world.alive[e]
        passable[world.agent_pos[e, dead, 0], world.agent_pos[e, dead, 1]] = False
        return passable

    def _targets(self, e: int, world: World, passable: np.ndarray) -> np.ndarray:
        known = self._known[e]
        free = known & passable
        uncovered = free & (world.visits[e] == 0)
        return (uncovered | (free & dilate_unknown(known))).ravel()

    def _dynamic(self, e: int, world: World) -> np.ndarray:
        p = self.config.window // 2
        seen = np.zeros(world.dyn_pos.shape[1], dtype=bool)
        for r, c in world.agent_pos[e]:
            seen |= (np.abs(world.dyn_pos[e] - np.array([r, c])) <= p).all(-1)
        dyn = dynamic_cells(world, e)
        w = self.config.width
        hidden = world.dyn_pos[e, ~seen]
        dyn[hidden[:, 0] * w + hidden[:, 1]] = False
        return dyn

    def _assign(
        self, dist: Distances, sources: np.ndarray, cand: np.ndarray, fixed: dict[int, np.ndarray]
    ) -> np.ndarray:
        """Burgard-style matching: after each pair is fixed, targets within `spread_radius`
        of the taken target cost the remaining agents more (see the module docstring)."""
        return match_targets(
            dist, sources, cand, fixed, spread=(self.spread_radius, self.spread_weight)
        )
