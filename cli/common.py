"""What every rwmu command shares: the catalog option, logging set-up, user-facing errors and its console entry."""

from __future__ import annotations

import argparse
import contextlib
import errno
import importlib
import io
import logging
import math
import os
import re
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path


def add_catalog_arg(p: argparse.ArgumentParser, top: bool = False) -> None:
    """``--catalog DIR``, before the command (``top``) or after it; after wins, absent leaves the top's value."""
    p.add_argument("--catalog", type=Path, default=None if top else argparse.SUPPRESS,
                   help="catalog folder (default: $RWMU_CATALOG, else ~/.cache/rwmu/catalog)")


def positive_seconds(text: str) -> float:
    """argparse type: a finite number > 0 (not 0, negative, nan or inf)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def assignment(text: str) -> tuple[str, str]:
    """argparse type: ``NAME=VALUE`` (e.g. ``--topic imu=/sensors/imu``) -> (NAME, VALUE); collect with ``dict()``."""
    name, sep, value = text.partition("=")
    if not (sep and name and value):
        raise argparse.ArgumentTypeError(f"must be NAME=VALUE, got {text!r}")
    return name, value


def seed(text: str) -> int:
    """argparse type: a whole number >= 0."""
    if not text.strip().isdigit():
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {text!r}")
    return int(text)


def count(text: str) -> int:
    """argparse type: a whole number >= 1, for budgets whose 0 would otherwise read as "the default"."""
    if not text.strip().isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text!r}")
    return int(text)


def port(text: str) -> int:
    """argparse type: a TCP port, 1..65535."""
    if not text.strip().isdigit() or not 1 <= int(text) <= 65535:
        raise argparse.ArgumentTypeError(f"must be a TCP port in 1..65535, got {text!r}")
    return int(text)


def finite_float(text: str) -> float:
    """argparse type: a finite number (not nan or inf)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def finite_numbers(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Make every ``type=float`` option of ``parser`` and of its subcommands refuse nan and inf; returns ``parser``.

    No rwmu setting means anything at nan or inf (``--lr inf`` used to reach the optimizer as a traceback), so
    each command's ``build_parser`` ends with this instead of repeating the check on every option.
    """
    for action in parser._actions:  # argparse keeps its options here; there is no public accessor
        if action.type is float:
            action.type = finite_float
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):  # aliases map to the same parser
                finite_numbers(sub)
    return parser


# Control characters shown escaped on a terminal: C0 but tab and newline, DEL and C1 (0x9b is a CSI on some
# terminals). A topic name in a log is data from the robot, and an escape sequence in it could clear the screen,
# retitle the window or hide text. Bold and reset (rsl_rl's iteration header) pass.
_CONTROL = re.compile(r"\x1b\[[01]?m|[\x00-\x08\x0b-\x1f\x7f-\x9f]")


def printable(text: str, keep: str = "") -> str:
    """``text`` with its control characters written as escapes (``\\x1b``), but tab, newline and those in ``keep``."""
    def escape(m: re.Match) -> str:
        s = m.group()
        return s if len(s) > 1 or s in keep else f"\\x{ord(s):02x}"

    return _CONTROL.sub(escape, text)


class _GuardedStream:
    """``sys.stdout`` / ``sys.stderr`` as a command sees them: a reader that left (``| head``) ends the printing, never
    the work; on a terminal, control characters from logs are shown escaped (:func:`printable`)."""

    def __init__(self, stream, keep: str):
        self._stream, self._keep, self.reader_left = stream, keep, False
        try:
            self._tty = bool(stream.isatty())
        except (AttributeError, ValueError, OSError):
            self._tty = False

    def write(self, text: str) -> int:
        if not self.reader_left:
            try:
                self._stream.write(printable(text, self._keep) if self._tty else text)
            except BrokenPipeError:
                self._left()
        return len(text)

    def flush(self) -> None:
        if not self.reader_left:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._left()

    def _left(self) -> None:
        self.reader_left = True
        try:  # point the descriptor at /dev/null: what is still buffered, and the interpreter's last flush, go there
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, self._stream.fileno())
            os.close(null)
        except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
            pass

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


class _Signals:
    """The SIGINT / SIGTERM a command got, even one that a library swallowed (a bare ``except:``)."""

    received: int | None = None


def _on_signal(signum: int, frame) -> None:
    _Signals.received = signum
    raise KeyboardInterrupt("SIGTERM" if signum == signal.SIGTERM else "SIGINT")


def interrupt_handled() -> None:
    """Tell :func:`run_main` that the command answered Ctrl-C as its normal end (``rwmu-viz --serve``): exit 0."""
    _Signals.received = None


def _interrupt_code(signum: int | None) -> int:
    return 143 if signum == signal.SIGTERM else 130


def _install_signals() -> dict[int, object]:
    """Ctrl-C and `kill` raise KeyboardInterrupt and are remembered; returns the handlers they replace."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    # A SIGINT ignored by the parent (a background job of a script, nohup) stays ignored, as Python itself leaves it.
    wanted = [s for s in (signal.SIGINT, signal.SIGTERM) if s != signal.SIGINT or
              signal.getsignal(s) is not signal.SIG_IGN]
    return {s: signal.signal(s, _on_signal) for s in wanted}


_OS_HINTS = {
    errno.ENOSPC: "the disk is full: free space, or write elsewhere (--out, or --catalog DIR / $RWMU_CATALOG)",
    errno.EDQUOT: "the disk quota is used up: free space, or write elsewhere (--out, or --catalog DIR)",
    errno.EFBIG: "a file reached the file size limit (`ulimit -f`): raise the limit, or write less",
    errno.EACCES: "choose a folder you may write to (--out, or --catalog DIR / $RWMU_CATALOG) or fix its permissions",
    errno.EPERM: "choose a folder you may write to (--out, or --catalog DIR / $RWMU_CATALOG) or fix its permissions",
    errno.EROFS: "the file system is read-only: write elsewhere (--out, or --catalog DIR / $RWMU_CATALOG)",
    errno.ENAMETOOLONG: "a name in the path is too long for the file system: use a shorter name or path",
    errno.ENOENT: "check the path and that its folders exist",
    errno.ENOTDIR: "a part of the path is a file, not a folder: check the path",
    errno.EEXIST: "a file is in the way where a folder is needed: check the path",
    errno.EISDIR: "the path is a folder where a file was expected: give a file path",
}


def shown_path(path: object, limit: int = 120) -> str:
    """A path for a message: cut in the middle past ``limit`` characters (a 5,000-character name stays one line)."""
    text = printable(os.fsdecode(path) if isinstance(path, (str, bytes, os.PathLike)) else str(path))
    if len(text) <= limit:
        return text
    return f"{text[:limit // 2]}...({len(text):,} characters)...{text[-limit // 4:]}"


def describe_os_error(err: OSError) -> str:
    """One line for an OSError from the environment: the path, what the system said, what to do."""
    what = err.strerror or str(err) or type(err).__name__
    where = f"{shown_path(err.filename)}: " if err.filename is not None else ""
    hint = _OS_HINTS.get(err.errno)
    if err.filename is not None and not os.environ.get("RWMU_CATALOG"):
        from rwmu_data.catalog import default_catalog

        home = str(default_catalog())
        if os.fsdecode(err.filename) == home or os.fsdecode(err.filename).startswith(home + os.sep) or \
                home.startswith(os.fsdecode(err.filename) + os.sep):  # no catalog was set: the default under HOME
            hint = f"no catalog was set and the default {shown_path(home)} cannot be used: pass --catalog DIR or " \
                   "set $RWMU_CATALOG"
    return f"{where}{what}" + (f"; {hint}" if hint else "")


@contextlib.contextmanager
def writing_under(path: str | Path):
    """Name ``path`` in an OSError raised inside that names no file (pyarrow's "Error writing bytes to file")."""
    try:
        yield
    except OSError as e:
        if e.filename is None and e.errno is not None:  # (errno, strerror) errors only: str() stays right
            e.filename = str(path)
        raise


def run_main(fn: Callable[[], int | None]) -> int:
    """Run a command: warnings as one line each, user errors as one line and exit code 2, no traceback.

    Bad state of the environment (a full disk, a read-only folder, a name too long) is one line and exit code 1;
    Ctrl-C is one line and 130 (`kill`: 143), even when a library swallowed it; a closed stdout (`| head`) ends the
    printing but not the work, and the exit code is the work's.
    """
    from rwmu_data.errors import RwmuError

    streams = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = _GuardedStream(sys.stdout, ""), _GuardedStream(sys.stderr, "\r")  # tqdm's \r
    logging.basicConfig(level=os.environ.get("RWMU_LOG", "WARNING"), format="%(levelname)s: %(message)s")
    _Signals.received = None
    handlers = _install_signals()  # a `kill` cleans up like Ctrl-C: temporaries removed, exit 143
    os.environ.setdefault("HF_HUB_OFFLINE", "1")  # datasets are local; never reach for a hub
    try:
        code = int(fn() or 0)
        if _Signals.received is not None:  # interrupted, but something swallowed it: the work may be incomplete
            print("interrupted; the command may not have finished its work: run it again", file=sys.stderr)
            return _interrupt_code(_Signals.received)
        return code
    except RwmuError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        print("interrupted; nothing half-written was kept", file=sys.stderr)
        return 143 if "SIGTERM" in str(e) else 130
    except OSError as e:  # the environment, not the input: a full disk, `ulimit -f`, a read-only folder, ...
        logging.getLogger("rwmu").debug("OSError", exc_info=True)  # RWMU_LOG=DEBUG shows where
        print(f"error: {describe_os_error(e)}", file=sys.stderr)
        return 1
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
        sys.stdout.flush()  # through the guard: a reader that left is found here, not at the interpreter's exit
        sys.stderr.flush()
        if isinstance(sys.stdout, _GuardedStream):
            sys.stdout, sys.stderr = streams


def _console(module: str) -> int:
    """A console script: Ctrl-C from the first import on (torch takes seconds) is one line and exit 130."""
    _Signals.received = None
    _install_signals()
    try:
        return importlib.import_module(module).main()
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return _interrupt_code(_Signals.received)


def rwmu_data() -> int:
    """``rwmu-data``."""
    return _console("cli.data")


def rwmu_train() -> int:
    """``rwmu-train``."""
    return _console("cli.train")


def rwmu_eval() -> int:
    """``rwmu-eval``."""
    return _console("cli.eval")


def rwmu_viz() -> int:
    """``rwmu-viz``."""
    return _console("cli.viz")


def rwmu_export() -> int:
    """``rwmu-export``."""
    return _console("cli.export")


def rwmu_repro() -> int:
    """``rwmu-repro``."""
    return _console("cli.repro")
