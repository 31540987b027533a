"""`ModelConfig`: which actor and critic networks a learner builds, and their widths."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from covermarl.config_io import check as _check
from covermarl.config_io import validate

__all__ = [
    "ACTOR_KINDS",
    "CRITIC_KINDS",
    "RECURRENT_ACTORS",
    "ActorKind",
    "CriticKind",
    "ModelConfig",
]

ActorKind = Literal["mlp", "cnn_lstm", "cnn"]
CriticKind = Literal["mlp", "cnn"]
ACTOR_KINDS: tuple[str, ...] = ("mlp", "cnn_lstm", "cnn")
CRITIC_KINDS: tuple[str, ...] = ("mlp", "cnn")
RECURRENT_ACTORS: frozenset[str] = frozenset({"cnn_lstm"})
"""Actor kinds with an LSTM state (sequence replay with burn-in)."""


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
    actor_conv2_stride: int = 1
    """Stride of the CNN actor's second conv: 1 = the paper (default); 2 = a speed option
    (each side of its output halved, ~3x fewer multiply-adds in the actor on 17x17 windows;
    measured effect: docs/training.md)."""

    def __post_init__(self) -> None:
        validate(self, "model", {"actor_hidden": ">= 1", "critic_hidden": ">= 1"})
        _check(
            self.actor_conv2_stride in (1, 2),
            f"model.actor_conv2_stride must be 1 or 2, got {self.actor_conv2_stride}",
        )

    @property
    def recurrent(self) -> bool:
        """True when the actor keeps an LSTM state between steps."""
        return self.actor in RECURRENT_ACTORS
