"""The atomic writer: a failed write keeps the old file and leaves no temporary behind."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from covermarl.io import atomic_path, write_json_atomic, write_text_atomic


def test_writes_and_replaces(tmp_path: Path) -> None:
    p = write_text_atomic(tmp_path / "sub" / "a.txt", "one")
    write_text_atomic(p, "two")
    assert p.read_text() == "two"
    write_json_atomic(tmp_path / "r.json", {"x": 1.5})
    assert json.loads((tmp_path / "r.json").read_text()) == {"x": 1.5}
    assert sorted(q.name for q in tmp_path.iterdir()) == ["r.json", "sub"]


def test_a_crash_keeps_the_old_file(tmp_path: Path) -> None:
    p = write_text_atomic(tmp_path / "a.txt", "old")
    with pytest.raises(RuntimeError), atomic_path(p) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash")
    assert p.read_text() == "old"
    assert [q.name for q in tmp_path.iterdir()] == ["a.txt"]
    with pytest.raises(ValueError):
        write_json_atomic(p, {"x": float("nan")})  # NaN refused unless allowed
    assert p.read_text() == "old"


def test_the_temporary_keeps_the_suffix(tmp_path: Path) -> None:
    with atomic_path(tmp_path / "fig.png") as tmp:
        assert tmp.suffix == ".png" and tmp.parent == tmp_path
        tmp.write_bytes(b"x")
