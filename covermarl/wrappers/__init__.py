"""Adapters to libraries users already have, each an optional extra (none is a dependency
of covermarl itself; importing an adapter without its extra raises `MissingExtraError`
naming the extra to install):

| module | adapter | extra |
| --- | --- | --- |
| `covermarl.wrappers.sb3` | `CoverageVecEnv`: an SB3 `VecEnv`, one sub-env per agent; | `sb3` |
| | `SB3Policy`: a saved MaskablePPO model as a covermarl `Policy` | |
| `covermarl.wrappers.torchrl_env` | `torchrl_env`: TorchRL's `PettingZooWrapper` | `torchrl` |
| `covermarl.wrappers.rllib_env` | `CoverageMultiAgentEnv`, `register_rllib_env` | `rllib` |
| `covermarl.wrappers.layouts` | the flat and RLlib observation layouts they share | none |

Examples: docs/integrations.md.
"""

from __future__ import annotations


class MissingExtraError(ImportError):
    """An adapter's library is not installed; the message names the extra to install."""


def missing_extra(extra: str, what: str, err: ImportError) -> MissingExtraError:
    """The error to raise when `what` cannot import its library (`err`)."""
    return MissingExtraError(
        f"{what} needs the `{extra}` extra: pip install 'covermarl[{extra}]' ({err})"
    )
