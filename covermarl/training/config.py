"""`ExperimentConfig`: everything a training run needs, one frozen dataclass per section.

Sections (YAML top-level keys): `env` (`EnvConfig`), `algo` (MADDPG), `model` (network
kinds and widths), `replay` (storage, PER, sequences), `curiosity`, `train` (schedule,
seeds, device), `eval` (final held-out evaluation). Every component of the paper's framework
is a switch here, not a code fork: `model.actor` (`mlp` | `cnn_lstm` | `cnn`),
`replay.prioritized`, `curiosity.enabled`, `env.observation` (`pil` | `etr`).

`load_experiment_config(path, overrides)` reads a YAML file and applies `key.sub=value`
overrides; unknown keys and out-of-range values raise `ConfigError`. The defaults of `algo`,
`replay` and `curiosity` are the paper's values (section 5.2).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from covermarl.config_io import ConfigError, apply_overrides, from_dict, load_yaml, to_dict
from covermarl.env.config import EnvConfig

__all__ = [
    "AlgoConfig",
    "ConfigError",
    "CuriosityConfig",
    "EvalConfig",
    "ExperimentConfig",
    "ModelConfig",
    "ReplayConfig",
    "TrainConfig",
    "load_experiment_config",
]

ActorKind = Literal["mlp", "cnn_lstm", "cnn"]
CriticKind = Literal["mlp", "cnn"]
Device = Literal["cpu", "cuda"]


def _check(cond: bool, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


@dataclass(frozen=True)
class AlgoConfig:
    """Discrete MADDPG (paper section 4.1, values of section 5.2)."""

    gamma: float = 0.95
    """Discount factor gamma."""
    tau: float = 0.01
    """Soft target update factor: theta' <- tau theta + (1 - tau) theta'."""
    actor_lr: float = 5e-4
    """Adam learning rate of the actors."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critics."""
    grad_clip: float | None = 0.5
    """Max gradient norm per network (None = no clipping); 0.5 as in Lowe et al.'s code."""
    gumbel_tau: float = 1.0
    """Temperature of the straight-through Gumbel-softmax (acting and actor loss)."""
    logit_reg: float = 1.0
    """Weight of the mean squared logits added to the actor loss (Lowe et al.'s p_reg). Their
    1e-3 lets the straight-through actor saturate within a few hundred updates (entropy ~0,
    greedy coverage below random on 5x5); 1.0 keeps it learning (docs/training.md)."""
    share_parameters: bool = False
    """False: one actor and one critic per agent (paper). True: one shared actor and one
    shared critic with an agent-id one-hot input (much faster on CPU)."""

    def __post_init__(self) -> None:
        _check(0.0 <= self.gamma <= 1.0, f"algo.gamma must be in [0, 1], got {self.gamma}")
        _check(0.0 < self.tau <= 1.0, f"algo.tau must be in (0, 1], got {self.tau}")
        _check(self.actor_lr > 0 and self.critic_lr > 0, "algo learning rates must be > 0")
        _check(
            self.grad_clip is None or self.grad_clip > 0,
            f"algo.grad_clip must be > 0 or null, got {self.grad_clip}",
        )
        _check(self.gumbel_tau > 0, f"algo.gumbel_tau must be > 0, got {self.gumbel_tau}")
        _check(self.logit_reg >= 0, f"algo.logit_reg must be >= 0, got {self.logit_reg}")


@dataclass(frozen=True)
class ModelConfig:
    """Network kinds and widths (paper section 5.2; see `covermarl.models`)."""

    actor: ActorKind = "mlp"
    """`mlp` (PIL, 3 layers), `cnn_lstm` (ETR CNN + 64-unit LSTM) or `cnn` (no-LSTM ablation)."""
    critic: CriticKind = "mlp"
    """`mlp` (PIL, 4 layers) or `cnn` (ETR: 2 conv layers + FC 256-128-64)."""
    actor_hidden: tuple[int, ...] = (128, 128)
    """Hidden widths of the MLP actor (two hidden layers = the paper's three layers)."""
    critic_hidden: tuple[int, ...] = (256, 256, 128)
    """Hidden widths of the MLP critic (three hidden layers = the paper's four layers)."""

    def __post_init__(self) -> None:
        _check(
            all(h > 0 for h in (*self.actor_hidden, *self.critic_hidden)),
            "model hidden widths must be > 0",
        )


@dataclass(frozen=True)
class ReplayConfig:
    """Replay storage and sampler (paper sections 4.4 and 5.2)."""

    capacity: int = 100_000
    """Transitions kept (one transition = one env step of all k agents)."""
    batch_size: int = 128
    """Loss-carrying transitions per update; recurrent actors draw ceil(batch_size / seq_len)
    windows of burn_in + seq_len steps."""
    prioritized: bool = False
    """Proportional prioritized replay (PER) on the critics' TD errors."""
    alpha: float = 0.6
    """PER exponent: p_i = (|delta_i| + eps)^alpha."""
    beta_start: float = 0.4
    """Initial IS exponent, annealed linearly to 1 over the run's updates."""
    eps: float = 1e-6
    """PER constant added to |delta|."""
    beta_steps: int | None = None
    """Updates over which beta reaches 1; None = the run's expected number of updates
    (fixed when the run starts, kept on resume)."""
    seq_len: int = 16
    """Recurrent actors: steps per window that carry the loss."""
    burn_in: int = 8
    """Recurrent actors: leading steps that only warm up the LSTM state (no loss)."""
    eta: float = 0.9
    """Sequence priority: eta * max_t |delta_t| + (1 - eta) * mean_t |delta_t| (R2D2)."""

    def __post_init__(self) -> None:
        _check(self.capacity >= 1, f"replay.capacity must be >= 1, got {self.capacity}")
        _check(self.batch_size >= 1, f"replay.batch_size must be >= 1, got {self.batch_size}")
        _check(0.0 <= self.alpha <= 1.0, f"replay.alpha must be in [0, 1], got {self.alpha}")
        _check(
            0.0 <= self.beta_start <= 1.0,
            f"replay.beta_start must be in [0, 1], got {self.beta_start}",
        )
        _check(self.eps > 0, f"replay.eps must be > 0, got {self.eps}")
        _check(
            self.beta_steps is None or self.beta_steps >= 0,
            f"replay.beta_steps must be >= 0 or null, got {self.beta_steps}",
        )
        _check(self.seq_len >= 1, f"replay.seq_len must be >= 1, got {self.seq_len}")
        _check(self.burn_in >= 0, f"replay.burn_in must be >= 0, got {self.burn_in}")
        _check(0.0 <= self.eta <= 1.0, f"replay.eta must be in [0, 1], got {self.eta}")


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
        _check(
            0.0 <= self.alpha_curiosity <= 1.0,
            f"curiosity.alpha_curiosity must be in [0, 1], got {self.alpha_curiosity}",
        )
        _check(self.lr > 0, f"curiosity.lr must be > 0, got {self.lr}")
        _check(self.embed_dim >= 1, f"curiosity.embed_dim must be >= 1, got {self.embed_dim}")
        _check(self.inverse_weight >= 0, "curiosity.inverse_weight must be >= 0")


@dataclass(frozen=True)
class TrainConfig:
    """Schedule, seeds and resources of a training run."""

    episodes: int = 5000
    """Training episodes (summed over the parallel envs); the paper trains 5000."""
    num_envs: int = 8
    """E parallel envs of the batched core collecting experience."""
    warmup_steps: int = 1000
    """Transitions collected with uniformly random allowed actions before learning starts."""
    updates_per_step: float = 0.25
    """Gradient updates per batched env step (E transitions); fractional values update every
    1/x steps, e.g. 0.25 = one update every 4 batched steps."""
    eval_every: int = 250
    """Held-out greedy evaluation every this many training episodes (0 = only at the end)."""
    eval_episodes: int = 20
    """Episodes of each periodic held-out evaluation (picks `best.pt`)."""
    checkpoint_every: int = 250
    """Write `last.pt` every this many episodes (and always at the end)."""
    save_replay: bool = False
    """Also store the replay storage in `last.pt` (exact resume; large)."""
    seed: int = 0
    """Base seed: network init, torch/numpy streams and the training env seeds."""
    device: Device = "cpu"
    """Torch device of the learner."""
    torch_threads: int = 1
    """torch.set_num_threads for the run (0 = torch's default). 1 is fastest for these small
    networks on a 2-core machine (measured: 8 ms vs 80 ms per update with 2 threads)."""
    log_every: int = 50
    """Write update metrics (losses, Q, entropy) every this many updates."""

    def __post_init__(self) -> None:
        _check(self.episodes >= 1, f"train.episodes must be >= 1, got {self.episodes}")
        _check(self.num_envs >= 1, f"train.num_envs must be >= 1, got {self.num_envs}")
        _check(self.warmup_steps >= 0, "train.warmup_steps must be >= 0")
        _check(
            self.updates_per_step >= 0,
            f"train.updates_per_step must be >= 0, got {self.updates_per_step}",
        )
        _check(self.eval_every >= 0, "train.eval_every must be >= 0")
        _check(self.eval_episodes >= 1, "train.eval_episodes must be >= 1")
        _check(self.checkpoint_every >= 1, "train.checkpoint_every must be >= 1")
        _check(self.seed >= 0, f"train.seed must be >= 0, got {self.seed}")
        _check(self.torch_threads >= 0, "train.torch_threads must be >= 0")
        _check(self.log_every >= 1, "train.log_every must be >= 1")


@dataclass(frozen=True)
class EvalConfig:
    """The held-out evaluation at the end of a run (greedy actions, odd seed stream)."""

    episodes: int = 100
    """Episodes of the final evaluation of `best.pt`."""
    seed: int = 0
    """Base seed of the held-out stream (`covermarl.evaluation.seeds.eval_seeds`)."""

    def __post_init__(self) -> None:
        _check(self.episodes >= 1, f"eval.episodes must be >= 1, got {self.episodes}")
        _check(self.seed >= 0, f"eval.seed must be >= 0, got {self.seed}")


@dataclass(frozen=True)
class ExperimentConfig:
    """A full training run: environment, learner, replay, curiosity, schedule, evaluation."""

    env: EnvConfig = field(default_factory=EnvConfig)
    """The coverage environment (`covermarl.env.config.EnvConfig`)."""
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    """MADDPG hyper-parameters."""
    model: ModelConfig = field(default_factory=ModelConfig)
    """Actor and critic networks."""
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    """Replay storage, PER and sequence windows."""
    curiosity: CuriosityConfig = field(default_factory=CuriosityConfig)
    """Curiosity intrinsic reward."""
    train: TrainConfig = field(default_factory=TrainConfig)
    """Training schedule and resources."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """Final held-out evaluation."""

    def __post_init__(self) -> None:
        recurrent = self.model.actor == "cnn_lstm"
        if recurrent:
            window = self.replay.seq_len + self.replay.burn_in
            steps = self.replay.capacity // self.train.num_envs
            _check(
                window <= steps,
                f"replay: burn_in + seq_len = {window} exceeds the {steps} steps per env the "
                f"capacity holds",
            )
        _check(
            self.replay.capacity >= self.train.num_envs,
            f"replay.capacity {self.replay.capacity} < train.num_envs {self.train.num_envs}",
        )

    @property
    def recurrent(self) -> bool:
        """True when the actor has an LSTM (sequence replay with burn-in)."""
        return self.model.actor == "cnn_lstm"

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (YAML-friendly)."""
        out: dict[str, Any] = to_dict(self)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ExperimentConfig:
        """Build from a nested mapping; unknown keys raise `ConfigError`."""
        return from_dict(cls, data, where="config")

    def replace(self, **sections: Any) -> ExperimentConfig:
        """A copy with whole sections replaced (validated again)."""
        import dataclasses

        return dataclasses.replace(self, **sections)


def load_experiment_config(
    path: str | Path | None, overrides: Sequence[str] = ()
) -> ExperimentConfig:
    """Read a YAML experiment config (None = all defaults) and apply `key.sub=value`
    overrides (values parsed as YAML). Unknown keys raise `ConfigError`."""
    data = {} if path is None else load_yaml(path)
    data = apply_overrides(data, list(overrides))
    return ExperimentConfig.from_dict(data)


def save_experiment_config(config: ExperimentConfig, path: str | Path) -> None:
    """Write the resolved config as YAML, atomically (temp file + os.replace)."""
    import os

    import yaml

    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(yaml.safe_dump(config.to_dict(), sort_keys=False))
    os.replace(tmp, p)
