"""The batched coverage environment: the only home of the rules.

Step is a fixed pipeline of named functions over arrays with a batch dimension E:
move_dynamic_obstacles -> resolve_agent_moves -> update_visits -> rewards -> observe.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from covermarl.env import observations as O
from covermarl.env import rewards as R
from covermarl.env import rng as hrng
from covermarl.env.config import EnvConfig
from covermarl.env.maps import generate_static, sample_starts
from covermarl.env.types import ACTION_DELTAS, NOOP, Observation, StepResult, World

_BATTERY_EPS = 1e-9


class EnvStateError(RuntimeError):
    """The environment was used out of order (e.g. step before reset)."""


def dynamic_choices(keys: np.ndarray, t: np.ndarray, n_obstacles: int) -> np.ndarray:
    """(E,m) int in 0..4: each obstacle's random-walk choice at step t (4 = stay), a hash of
    the episode's obstacle key, t and the obstacle index (see `covermarl.env.rng`)."""
    j = np.arange(n_obstacles, dtype=np.uint64)
    u = hrng.hash_u64(keys[:, None], t[:, None], j[None, :])
    return (u % np.uint64(5)).astype(np.int64)


class CoverageCore:
    """E multi-agent coverage environments stepped at once (paper sections 3 and 5.1).

    **Grid.** H x W cells, static obstacles (`#`), one connected free region. k agents and m
    dynamic obstacles on distinct free cells.

    **Actions** (E,k) int: 0 Up (row-1), 1 Down (row+1), 2 Left (col-1), 3 Right (col+1),
    4 NoOp. The mask forbids moves off the grid or into static obstacles; NoOp is always
    allowed; an agent with an empty battery may only NoOp. A masked action raises
    ValueError (`invalid_action="raise"`) or is played as NoOp (`"noop"`).

    **Step pipeline.**
    1. `move_dynamic_obstacles`: in index order, each takes a seeded random step (or stays)
       to a free neighbour not held by an agent, static or dynamic obstacle.
    2. `resolve_agent_moves`: simultaneous; a move fails (agent stays) when its target holds
       a dynamic obstacle, an agent that stays put, is also the target of a lower-index
       moving agent, or is a swap; repeated until no new failure.
    3. `update_visits`: V_tot(target) += 1 per successful move (start cells count 1 at reset;
       NoOp and failed moves do not count).
    4. rewards, with V = V_tot of the entered cell before this step:

       | term | value |
       | --- | --- |
       | cover | +10 if moved into a cell with V = 0 |
       | overlap | -min(0.5 V^1.5, 5) if moved into a cell with V >= 1 |
       | energy | -(lambda1 * 1 + lambda2 * 0) for a move attempt, -lambda3 for NoOp |
       | collision | -10 if the move failed (occupied target); else -1 if a dynamic |
       |           | obstacle in the window is within d_margin (Manhattan) after the |
       |           | move; else 0 |

       Agents whose battery was already empty get 0 on every term. Total = sum of terms.
    5. battery: a move attempt drains lambda1 * d, a NoOp `idle_drain`; at zero the agent
       is terminated and stays in its cell as an obstacle.
    6. `observe`: windows, masks, global state (see `Observation`).

    **Episode.** Terminated when every free cell is covered or every agent is terminated;
    truncated at `max_steps`. With `autoreset=True` a finished env starts its next episode in
    the same step (`StepResult.final_obs` keeps the last observation); with False it freezes
    (no movement, zero rewards) until `reset`.

    **Seeds.** `reset(seed)` seeds env i with `seed + i` (or `seeds[i]` for a sequence). All
    randomness is a hash of the env's seed, episode number and step (`covermarl.env.rng`), so
    env i of a batch, auto-resets included, equals a single env seeded s_i.
    """

    def __init__(self, config: EnvConfig, num_envs: int = 1, autoreset: bool = True) -> None:
        if not isinstance(config, EnvConfig):
            raise TypeError(f"config must be an EnvConfig, got {type(config).__name__}")
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.config = config
        self.num_envs = num_envs
        self.autoreset = autoreset
        self.n_agents = config.n_agents
        self.height, self.width = config.height, config.width
        self.window = config.window
        self.pad = config.window // 2
        e, k, m = num_envs, self.n_agents, config.n_dynamic_obstacles
        h, w = self.height, self.width
        self.world = World(
            static=np.zeros((e, h, w), dtype=bool),
            agent_pos=np.zeros((e, k, 2), dtype=np.int64),
            dyn_pos=np.zeros((e, m, 2), dtype=np.int64),
            visits=np.zeros((e, h, w), dtype=np.int32),
            battery=np.zeros((e, k), dtype=np.float64),
            alive=np.zeros((e, k), dtype=bool),
            t=np.zeros(e, dtype=np.int64),
            free_cells=np.ones(e, dtype=np.int64),
            covered=np.zeros(e, dtype=np.int64),
            done=np.zeros(e, dtype=bool),
        )
        self._canvas = np.zeros((e, h + 2 * self.pad, w + 2 * self.pad, 3), dtype=np.uint8)
        self._env_keys = np.zeros(e, dtype=np.uint64)  # per env, from its seed
        self._episode = np.zeros(e, dtype=np.int64)  # episodes started since seeding
        self._dyn_keys = np.zeros(e, dtype=np.uint64)  # per episode, for obstacle walks
        self._seeded = False
        self._first = np.ones(e, dtype=bool)
        self._move_ok = np.zeros((e, h, w, 5), dtype=bool)  # static part of the masks
        self._obs: Observation | None = None

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | Sequence[int] | None = None) -> Observation:
        """Start a new episode in every env. seed: int (env i gets seed + i), E ints, or None
        (continue each env's episode sequence; fresh entropy on the first reset)."""
        n = self.num_envs
        if seed is None and not self._seeded:
            seed = [int(s) for s in np.random.SeedSequence().generate_state(n, np.uint64)]
        if seed is not None:
            seeds = [int(seed) + i for i in range(n)] if np.isscalar(seed) else list(seed)  # type: ignore[arg-type]
            if len(seeds) != n:
                raise ValueError(f"reset got {len(seeds)} seeds for {n} envs")
            self._env_keys[:] = [hrng.seed_key(s) for s in seeds]
            self._episode[:] = -1
            self._seeded = True
        self._new_episodes(np.arange(n))
        self.world.done[:] = False
        self._obs = self.observe()
        return self._obs

    def _new_episodes(self, idx: np.ndarray) -> None:
        """Start the next episode of the envs `idx` (D,): map, starts, obstacle key."""
        cfg, w, p = self.config, self.world, self.pad
        self._episode[idx] += 1
        keys, eps = self._env_keys[idx], self._episode[idx]
        static = generate_static(cfg, keys, eps)  # (D,H,W)
        agents, dyn = sample_starts(cfg, static, keys, eps)  # (D,k,2), (D,m,2)
        self._dyn_keys[idx] = hrng.hash_u64(keys, eps, hrng.DYNAMIC)
        d = np.arange(len(idx))[:, None]
        w.static[idx] = static
        w.agent_pos[idx] = agents
        w.dyn_pos[idx] = dyn
        visits = np.zeros(static.shape, dtype=np.int32)
        visits[d, agents[..., 0], agents[..., 1]] = 1
        w.visits[idx] = visits
        cap = cfg.battery_capacity
        w.battery[idx] = np.inf if cap is None else cap
        w.alive[idx] = True
        w.t[idx] = 0
        w.free_cells[idx] = (~static).reshape(len(idx), -1).sum(1)
        w.covered[idx] = self.n_agents
        c = np.zeros((len(idx), *self._canvas.shape[1:]), dtype=np.uint8)
        c[..., O.STATIC] = 1
        c[:, p : p + self.height, p : p + self.width, O.STATIC] = static
        c[d, agents[..., 0] + p, agents[..., 1] + p, O.OCC] = O.AGENT
        c[d, dyn[..., 0] + p, dyn[..., 1] + p, O.OCC] = O.DYNAMIC
        c[d, agents[..., 0] + p, agents[..., 1] + p, O.VISITS] = 1
        self._canvas[idx] = c
        self._move_ok[idx] = O.move_table(c, p)
        self._first[idx] = True

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every env one step. actions (E,k) int in 0..4 -> `StepResult`."""
        if self._obs is None:
            raise EnvStateError("step() called before reset()")
        w, cfg = self.world, self.config
        running = ~w.done  # frozen envs (autoreset off) do nothing
        active = w.alive & running[:, None]  # (E,k) agents that act this step
        actions = self._check_actions(actions, self._obs.mask, running)

        self.move_dynamic_obstacles(running)
        attempted = active & (actions != NOOP)
        moved, collided, targets = self.resolve_agent_moves(actions, attempted)
        v_prev = self.update_visits(moved, targets)
        energy, depleted = self.drain_battery(attempted, active)
        near = O.near_dynamic(w.agent_pos, w.dyn_pos, cfg.window, cfg.d_margin) & active

        terms = np.stack(
            [
                R.cover_reward(moved, v_prev, cfg),
                R.overlap_reward(moved, v_prev, cfg),
                R.energy_reward(attempted, active, cfg),
                R.collision_reward(collided, near & ~collided, cfg),
            ],
            axis=-1,
        )  # (E,k,4)
        w.t += running
        terminated = running & ((w.covered == w.free_cells) | ~w.alive.any(-1))
        truncated = running & ~terminated & (w.t >= cfg.max_steps)
        agent_terminated = ~w.alive | terminated[:, None]
        coverage = w.coverage.astype(np.float64)

        self._first[:] = False
        obs = self.observe()
        done = terminated | truncated
        done_idx = np.flatnonzero(done)
        final_obs = obs.select(done_idx)
        if done_idx.size:
            if self.autoreset:
                self._new_episodes(done_idx)
                obs.assign(done_idx, self.observe(done_idx))
            else:
                w.done |= done
        self._obs = obs
        return StepResult(
            obs=obs,
            final_obs=final_obs,
            done_idx=done_idx,
            reward=terms.sum(-1, dtype=np.float32),
            reward_terms=terms,
            terminated=terminated,
            truncated=truncated,
            agent_terminated=agent_terminated,
            coverage=coverage,
            moved=moved,
            collided=collided,
            near_obstacle=near & ~collided,
            energy=energy,
            depleted=depleted,
        )

    def _check_actions(
        self, actions: np.ndarray, mask: np.ndarray, running: np.ndarray
    ) -> np.ndarray:
        e, k = self.num_envs, self.n_agents
        a = np.asarray(actions)
        if a.shape != (e, k):
            raise ValueError(f"actions must have shape (E, k) = {(e, k)}, got {a.shape}")
        if not np.issubdtype(a.dtype, np.integer):
            raise TypeError(f"actions must be integers, got dtype {a.dtype}")
        if a.size and (a.min() < 0 or a.max() > NOOP):
            bad = np.argwhere((a < 0) | (a > NOOP))[0]
            raise ValueError(
                f"action {int(a[tuple(bad)])} of env {bad[0]} agent_{bad[1]} is outside 0..4"
            )
        a = a.astype(np.int64)
        allowed = np.take_along_axis(mask, a[..., None], axis=-1)[..., 0] | ~running[:, None]
        if not allowed.all():
            if self.config.invalid_action == "raise":
                env_i, agent_i = np.argwhere(~allowed)[0]
                raise ValueError(
                    f"masked action {int(a[env_i, agent_i])} for agent_{agent_i} in env {env_i} "
                    f"(allowed: {np.flatnonzero(mask[env_i, agent_i]).tolist()})"
                )
            a = np.where(allowed, a, NOOP)
        return np.where(running[:, None], a, NOOP)

    # --- pipeline stages (each mutates only the state it names) -----------------------
    def move_dynamic_obstacles(self, running: np.ndarray) -> None:
        """Stage 1: dynamic obstacles take their seeded random-walk step, in index order."""
        w, c, p = self.world, self._canvas, self.pad
        m = w.dyn_pos.shape[1]
        if m == 0:
            return
        choice = dynamic_choices(self._dyn_keys, w.t, m)  # (E,m)
        e = np.arange(self.num_envs)
        for j in range(m):
            old = w.dyn_pos[:, j]
            new = old + ACTION_DELTAS[choice[:, j]]
            cell = c[e, new[:, 0] + p, new[:, 1] + p]  # padding reads as static
            ok = running & (cell[:, O.STATIC] == 0) & (cell[:, O.OCC] == 0) & (choice[:, j] < 4)
            if ok.any():
                eo = e[ok]
                c[eo, old[ok, 0] + p, old[ok, 1] + p, O.OCC] = 0
                c[eo, new[ok, 0] + p, new[ok, 1] + p, O.OCC] = O.DYNAMIC
                w.dyn_pos[ok, j] = new[ok]

    def resolve_agent_moves(
        self, actions: np.ndarray, attempted: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stage 2: simultaneous moves. Returns moved (E,k), collided (E,k), targets (E,k,2)."""
        w, c, p = self.world, self._canvas, self.pad
        pos = w.agent_pos
        targets = pos + ACTION_DELTAS[actions]
        e = np.arange(self.num_envs)[:, None]
        # Only attempted moves are checked; their targets are in the grid (mask).
        tgt_safe = np.where(attempted[..., None], targets, pos)
        fail = attempted & (c[e, tgt_safe[..., 0] + p, tgt_safe[..., 1] + p, O.OCC] == O.DYNAMIC)
        tflat = tgt_safe[..., 0] * self.width + tgt_safe[..., 1]
        pflat = pos[..., 0] * self.width + pos[..., 1]
        k = self.n_agents
        lower = np.tril(np.ones((k, k), dtype=bool), -1)  # lower[i, j]: j < i
        into = tflat[:, :, None] == pflat[:, None, :]  # i targets j's cell
        same = (tflat[:, :, None] == tflat[:, None, :]) & lower
        for _ in range(k + 1):
            still = attempted & ~fail
            stays = ~still
            hit_stayer = (into & stays[:, None, :]).any(-1)
            contested = (same & still[:, None, :]).any(-1)
            swap = (into & np.swapaxes(into, 1, 2) & still[:, None, :]).any(-1)
            new_fail = still & (hit_stayer | contested | swap)
            if not new_fail.any():
                break
            fail |= new_fail
        moved = attempted & ~fail
        collided = attempted & fail
        if moved.any():
            old = pos.copy()
            eidx = np.broadcast_to(e, moved.shape)
            c[eidx[moved], old[moved][:, 0] + p, old[moved][:, 1] + p, O.OCC] = 0
            pos[moved] = targets[moved]
            c[eidx[moved], pos[moved][:, 0] + p, pos[moved][:, 1] + p, O.OCC] = O.AGENT
        return moved, collided, targets

    def update_visits(self, moved: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Stage 3: V_tot += 1 on entered cells. Returns V_tot before the visit (E,k) int32."""
        w, c, p = self.world, self._canvas, self.pad
        e = np.broadcast_to(np.arange(self.num_envs)[:, None], moved.shape)
        v_prev = w.visits[e, targets[..., 0].clip(0, self.height - 1),
                          targets[..., 1].clip(0, self.width - 1)]  # fmt: skip
        v_prev = np.where(moved, v_prev, 0)
        if moved.any():
            em, rm, cm = e[moved], targets[moved][:, 0], targets[moved][:, 1]
            w.visits[em, rm, cm] += 1  # targets of successful moves are distinct per env
            c[em, rm + p, cm + p, O.VISITS] = np.minimum(w.visits[em, rm, cm], 255)
            np.add.at(w.covered, em, (v_prev[moved] == 0).astype(np.int64))
        return v_prev

    def drain_battery(
        self, attempted: np.ndarray, active: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Battery: drains (E,k) float32 and which agents ran empty this step (E,k) bool."""
        w, cfg = self.world, self.config
        drain = np.where(attempted, cfg.lambda1 * 1.0, cfg.idle_drain) * active
        if cfg.battery_capacity is None:
            return drain.astype(np.float32), np.zeros_like(active)
        w.battery -= drain
        depleted = active & (w.battery <= _BATTERY_EPS)
        w.battery[depleted] = 0.0
        w.alive &= ~depleted
        return drain.astype(np.float32), depleted

    # ------------------------------------------------------------------ observe
    def observe(self, rows: np.ndarray | None = None) -> Observation:
        """Stage 6: observations of the current state (see `Observation`), of all envs or
        of the envs indexed by `rows`."""
        w, cfg = self.world, self.config
        sel = slice(None) if rows is None else rows
        canvas, agent_pos, alive = self._canvas[sel], w.agent_pos[sel], w.alive[sel]
        n_env = canvas.shape[0]
        etr = O.crop_windows(canvas, agent_pos, self.window, self.pad)
        pos = O.normalised_positions(agent_pos, self.height, self.width)
        cov = (w.covered[sel] / w.free_cells[sel]).astype(np.float32)
        if cfg.battery_capacity is None:
            batt = np.ones(alive.shape, dtype=np.float32)
        else:
            batt = (w.battery[sel] / cfg.battery_capacity).astype(np.float32)
        if cfg.observation == "pil":
            grid, vector = O.pil_codes(etr), pos
        else:
            k = self.n_agents
            extra = np.stack([np.repeat(cov[:, None], k, 1), batt], axis=-1)
            grid, vector = etr, np.concatenate([pos, extra], axis=-1)
        state_vector = np.concatenate(
            [
                cov[:, None],
                (w.t[sel] / cfg.max_steps).astype(np.float32)[:, None],
                np.concatenate([pos, batt[..., None]], axis=-1).reshape(n_env, -1),
            ],
            axis=-1,
        )
        return Observation(
            grid=grid,
            vector=vector.astype(np.float32),
            mask=O.action_masks(self._move_ok[sel], agent_pos, alive),
            state_grid=O.global_state_grid(canvas, agent_pos, self.pad),
            state_vector=state_vector.astype(np.float32),
            first=self._first[sel].copy(),
        )

    @property
    def last_obs(self) -> Observation:
        """The observation returned by the latest reset/step."""
        if self._obs is None:
            raise EnvStateError("no observation before reset()")
        return self._obs

    # shapes, for learners and spaces
    @property
    def grid_shape(self) -> tuple[int, int, int]:
        """(C, z, z) of one agent's window."""
        return (1 if self.config.observation == "pil" else 3, self.window, self.window)

    @property
    def vector_dim(self) -> int:
        """V of one agent's observation vector."""
        return 2 if self.config.observation == "pil" else 4

    @property
    def state_shape(self) -> tuple[int, int, int]:
        """(5, H, W) of the global state grid."""
        return (5, self.height, self.width)

    @property
    def state_vector_dim(self) -> int:
        """Length of the global state vector."""
        return 2 + 3 * self.n_agents
