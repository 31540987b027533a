"""`ReplayConfig`: replay storage, the PER sampler and recurrent sequence windows."""

from __future__ import annotations

from dataclasses import dataclass

from covermarl.config_io import check as _check

__all__ = ["ReplayConfig"]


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
