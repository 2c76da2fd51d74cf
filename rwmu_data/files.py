"""Writing a file so that a reader never sees half of it: write beside it under a unique name, then rename.

One home for the pattern every writer of rwmu uses (checkpoints, policies, JSON reports, figures, exports): a
crash or a full disk leaves the old file, and two writers never share a temporary name.
"""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any


def atomic_write(path: str | Path, write: Callable[[Path], Any]) -> None:
    """Call ``write(tmp)`` for a fresh temporary path beside ``path``, then rename it onto ``path``.

    The temporary file (``.NAME.tmp-PID-RANDOM``) is removed if ``write`` fails, and one left by a killed writer
    is removed by :func:`remove_stale_temporaries`; the parent folder is created if needed.

    Raises:
        OSError: the write failed (a full disk, ``ulimit -f``, a read-only folder), with ``filename`` set to
            ``path`` where the writer did not name it (pyarrow and torch do not).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except OSError as err:
        # (errno, strerror) errors only, so that str() stays right; the file the user named, not its temporary
        if err.errno is not None and err.filename in (None, str(tmp)):
            err.filename = str(path)
        raise
    except RuntimeError as err:  # torch.save reports a failed write as "[enforce fail at inline_container.cc...]"
        text = str(err)
        if "inline_container" not in text and "PytorchStreamWriter" not in text:
            raise
        if "open file failed" in text:  # "... open file failed with strerror: No such file or directory"
            raise OSError(errno.EIO, f"cannot open it for writing ({text.partition('strerror: ')[2][:80]})",
                          str(path)) from err
        raise OSError(_short_write_errno(path), f"the file could not be written whole ({text[:80]})",
                      str(path)) from err
    finally:
        tmp.unlink(missing_ok=True)


def _short_write_errno(path: Path) -> int:
    """What most likely cut a write short that reported no errno: a file size limit, else a full disk."""
    try:
        import resource

        if resource.getrlimit(resource.RLIMIT_FSIZE)[0] != resource.RLIM_INFINITY:
            return errno.EFBIG
    except (ImportError, OSError, ValueError):
        pass
    try:
        if shutil.disk_usage(path.parent).free < 64 << 20:
            return errno.ENOSPC
    except OSError:
        pass
    return errno.EIO


def remove_stale_temporaries(folder: str | Path) -> list[Path]:
    """Delete the ``.NAME.tmp-PID-*`` files of :func:`atomic_write` in ``folder`` whose writer is gone (kill -9).

    Temporaries of a live process (another user's included) are kept. Returns the removed paths.
    """
    removed = []
    for tmp in Path(folder).glob(".*.tmp-*"):
        m = re.fullmatch(r"\..+\.tmp-(?:(\d+)-)?[0-9a-f]{8}", tmp.name)
        if m is None or not tmp.is_file():
            continue
        if _alive(int(m[1])) if m[1] else time.time() - tmp.stat().st_mtime < 86400:  # an older rwmu's: no pid
            continue
        tmp.unlink(missing_ok=True)
        removed.append(tmp)
    return removed


def _alive(pid: int) -> bool:
    if pid == os.getpid():  # this process writes nothing while it cleans up: a killed run's pid, reused
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    except (OSError, OverflowError):  # a pid the system cannot signal (too large, ...): nobody
        return False
    return True


def write_json(path: str | Path, data: Any) -> None:
    """``data`` as indented JSON with sorted keys (stable bytes for the same content), written atomically."""
    atomic_write(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2, sort_keys=True)))


__all__ = ["atomic_write", "remove_stale_temporaries", "write_json"]
