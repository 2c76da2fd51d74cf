"""Writing a file so that a reader never sees half of it: write beside it under a unique name, then rename.

One home for the pattern every writer of rwmu uses (checkpoints, policies, JSON reports, figures, exports): a
crash or a full disk leaves the old file, and two writers never share a temporary name.
"""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any


def atomic_write(path: str | Path, write: Callable[[Path], Any]) -> None:
    """Call ``write(tmp)`` for a fresh temporary path beside ``path``, then rename it onto ``path``.

    The temporary file is removed if ``write`` fails; the parent folder is created if needed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{uuid.uuid4().hex[:8]}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json(path: str | Path, data: Any) -> None:
    """``data`` as indented JSON with sorted keys (stable bytes for the same content), written atomically."""
    atomic_write(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2, sort_keys=True)))


__all__ = ["atomic_write", "write_json"]
