"""Array containers passed between the core, policies and learners (batch first)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ACTION_NAMES = ("up", "down", "left", "right", "noop")
"""Action table: index -> name."""
N_ACTIONS = 5
NOOP = 4
# (d_row, d_col) per action; NoOp stays.
ACTION_DELTAS = np.array([[-1, 0], [1, 0], [0, -1], [0, 1], [0, 0]], dtype=np.int64)

REWARD_TERMS = ("cover", "overlap", "energy", "collision")
"""The paper's four terms: the first four entries of the last axis of
`StepResult.reward_terms` (extra terms follow, `covermarl.env.rewards.reward_term_names`)."""

STATE_CHANNELS = ("agents", "dynamic_obstacles", "static_obstacles", "visits", "covered")
"""Channels of `Observation.state_grid`."""

ETR_CHANNELS = ("occupancy", "static_obstacles", "visits")
"""Channels of the ETR window; PIL has one channel of `PIL_CODES`."""

PIL_CODES = {"free": 0, "static": 1, "dynamic": 2, "agent": 3}
"""Cell codes of the PIL window (cells outside the grid read as static)."""

COVERAGE_MAP_CHANNELS = ("covered", "free")
"""Channels of `Observation.coverage_map`: fractions of each block's cells."""


@dataclass
class World:
    """Raw batched state of E environments. Only the core writes it.

    Shapes: static (E,H,W) bool; agent_pos (E,k,2) int64 (row, col); dyn_pos (E,m,2) int64;
    visits (E,H,W) int32 = V_tot; battery (E,k) float64 (inf when unlimited);
    alive (E,k) bool (battery not empty); t (E,) int64 steps taken; free_cells (E,) int64;
    covered (E,) int64 cells with V_tot >= 1; done (E,) bool (finished, only without autoreset).
    """

    static: np.ndarray
    agent_pos: np.ndarray
    dyn_pos: np.ndarray
    visits: np.ndarray
    battery: np.ndarray
    alive: np.ndarray
    t: np.ndarray
    free_cells: np.ndarray
    covered: np.ndarray
    done: np.ndarray

    @property
    def coverage(self) -> np.ndarray:
        """(E,) float64 fraction of free cells with V_tot >= 1."""
        return self.covered / self.free_cells

    def copy(self) -> World:
        """Deep copy (snapshots for evaluation and rendering)."""
        return World(**{k: v.copy() for k, v in self.__dict__.items()})


@dataclass
class Observation:
    """What every policy sees for one step of a batch.

    grid (E,k,C,z,z) uint8: PIL C=1 codes `PIL_CODES`; ETR C=3 `ETR_CHANNELS`
      (occupancy 1 agent / 2 dynamic obstacle, the centre is the agent itself; static 1 incl.
      outside the grid; visits min(V_tot, 255)).
    vector (E,k,V) float32: PIL V=2 (row/(H-1), col/(W-1)); ETR V=4 (+ coverage fraction,
      battery fraction).
    mask (E,k,5) bool: True = allowed; NoOp always allowed.
    state_grid (E,5,H,W) uint8: `STATE_CHANNELS` (agents hold 1 + agent index; visits clipped).
    state_vector (E, 2 + 3k) float32: coverage, t / max_steps, then per agent (row, col,
      battery fraction) with positions normalised as above.
    first (E,) bool: first observation of an episode.
    coverage_map (E,k,2,G,G) float32: with `EnvConfig.coverage_map` = G, the whole grid
      around each agent in G x G blocks (`COVERAGE_MAP_CHANNELS`: covered and free fraction
      of each block's cells; see `CoverageCore`); (E,k,2,0,0), empty, when off.
    """

    grid: np.ndarray
    vector: np.ndarray
    mask: np.ndarray
    state_grid: np.ndarray
    state_vector: np.ndarray
    first: np.ndarray
    # None is replaced by the empty (E,k,2,0,0) map, so every field is an array
    coverage_map: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.coverage_map is None:
            e, k = self.grid.shape[:2]
            self.coverage_map = np.zeros((e, k, 2, 0, 0), dtype=np.float32)

    def select(self, rows: np.ndarray) -> Observation:
        """Observation of a subset of envs (`rows` index or bool mask over E)."""
        return Observation(**{k: v[rows] for k, v in self.__dict__.items()})

    def assign(self, rows: np.ndarray, other: Observation) -> None:
        """Overwrite the rows `rows` of every array in place with `other`'s."""
        for k, v in self.__dict__.items():
            v[rows] = getattr(other, k)

    def copy(self) -> Observation:
        """Deep copy."""
        return Observation(**{k: v.copy() for k, v in self.__dict__.items()})


def learner_vector(obs: Observation, width: int | None = None) -> np.ndarray:
    """(E,k,V+M) float32: each agent's `vector` followed by its flattened `coverage_map`
    (channel-major, M = 2 G G): the one vector input of every learner's actor (and local
    critic, curiosity module, stored transitions). `obs.vector` itself when the map is off,
    so networks, storage and numbers are exactly those of a config without it.

    Lives here, beside `Observation`, so the env's adapters (SB3) and the learners share it;
    `covermarl.buffers.schema.ObsDims` has its widths (`coverage_map_dim`,
    `learner_vector_dim`). ``width``: the width the networks were built for; another width
    raises ValueError naming `env.coverage_map` (a policy trained with a map, played
    without one, or the reverse)."""
    cmap = obs.coverage_map
    if cmap.shape[-1] == 0:
        out = obs.vector
    else:
        e, k = obs.vector.shape[:2]
        out = np.concatenate([obs.vector, cmap.reshape(e, k, -1)], axis=-1)
    if width is not None and out.shape[-1] != width:
        g = cmap.shape[-1]
        raise ValueError(
            f"the observation's learner vector has {out.shape[-1]} floats (vector "
            f"{obs.vector.shape[-1]} + 2x{g}x{g} coverage map, env.coverage_map={g}) but the "
            f"networks take {width}: play the policy on an env with the env.coverage_map "
            "it was trained with"
        )
    return out


@dataclass
class StepResult:
    """Outcome of one batched step.

    obs: next observation (already the new episode's first one for auto-reset envs).
    done_idx (D,) int64: envs whose episode ended this step.
    final_obs: the last observation of those D finished episodes (rows follow done_idx).
    reward (E,k) float32 = sum of reward_terms (E,k,4+n) float32: the paper's four in
    `REWARD_TERMS` order, then the n `EnvConfig.extra_rewards` (names: `CoverageCore.reward_terms`,
    `rewards.reward_term_names(config)`).
    terminated (E,) bool: all free cells covered or every agent out of battery.
    truncated (E,) bool: max_steps reached without termination.
    agent_terminated (E,k) bool: the agent's battery is empty or the episode terminated.
    coverage (E,) float64: after this step (of the finished episode where one ended).
    moved (E,k) bool successful moves; collided (E,k) bool -10 events; near_obstacle (E,k)
    bool -1 events; energy (E,k) float32 battery drained; depleted (E,k) bool battery ran out
    this step.
    """

    obs: Observation
    final_obs: Observation
    done_idx: np.ndarray
    reward: np.ndarray
    reward_terms: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    agent_terminated: np.ndarray
    coverage: np.ndarray
    moved: np.ndarray
    collided: np.ndarray
    near_obstacle: np.ndarray
    energy: np.ndarray
    depleted: np.ndarray

    @property
    def done(self) -> np.ndarray:
        """(E,) bool: terminated or truncated."""
        return self.terminated | self.truncated

    def next_obs(self) -> Observation:
        """The true next observation of every env (final_obs where an episode ended): what
        a replay buffer stores as s'. A copy when some env reset, else `obs` itself."""
        if self.done_idx.size == 0:
            return self.obs
        out = self.obs.copy()
        out.assign(self.done_idx, self.final_obs)
        return out
