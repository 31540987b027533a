"""Atomic file writes: the one place the codebase writes result files.

Every writer goes through `atomic_path`: the data lands in a temporary file in the target's
folder, which then replaces the target with `os.replace` (atomic on POSIX), so a crash never
leaves a half-written checkpoint, log, report or figure and never destroys the previous one.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

__all__ = ["atomic_path", "write_json_atomic", "write_text_atomic"]


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path` (same suffix, so writers that infer the format
    from it still work); on success it replaces `path`, on error it is removed."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp" + p.suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.replace(tmp, p)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write `text` to `path` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json_atomic(
    path: str | Path,
    obj: Any,
    indent: int = 2,
    allow_nan: bool = False,
    default: Callable[[Any], Any] | None = None,
    newline: bool = True,
) -> Path:
    """JSON-dump `obj` to `path` atomically (NaN refused unless `allow_nan`)."""
    text = json.dumps(obj, indent=indent, allow_nan=allow_nan, default=default)
    return write_text_atomic(path, text + ("\n" if newline else ""))
