"""Without its library an adapter fails at import with an error naming the extra."""

from __future__ import annotations

import importlib
import sys

import pytest

from covermarl.wrappers import MissingExtraError

CASES = [
    ("covermarl.wrappers.sb3", "stable_baselines3", "sb3"),
    ("covermarl.wrappers.torchrl_env", "torchrl", "torchrl"),
    ("covermarl.wrappers.rllib_env", "ray", "rllib"),
]


@pytest.mark.parametrize(("module", "library", "extra"), CASES)
def test_missing_library_names_the_extra(
    module: str, library: str, extra: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a None entry in sys.modules makes `import library` raise ImportError
    for name in list(sys.modules):
        if name == library or name.startswith(f"{library}."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, library, None)
    monkeypatch.delitem(sys.modules, module, raising=False)
    with pytest.raises(MissingExtraError, match=rf"pip install 'covermarl\[{extra}\]'"):
        importlib.import_module(module)
    monkeypatch.delitem(sys.modules, module, raising=False)
