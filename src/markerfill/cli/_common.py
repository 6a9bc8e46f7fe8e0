"""What every subcommand shares: streams, exit codes, one-line errors, progress bars."""

from __future__ import annotations

import contextlib
import enum
import signal
import sys
import threading
from dataclasses import dataclass, field
from typing import IO


class ExitStatus(enum.IntEnum):
    OK = 0
    FAILED = 1  # some of the work failed (e.g. a batch with bad trials)
    USAGE = 2
    BAD_INPUT = 3
    INTERRUPTED = 130  # SIGINT (Ctrl-C): 128 + 2
    TERMINATED = 143  # SIGTERM, handled like Ctrl-C: 128 + 15


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: handled as Ctrl-C is (cleanup, summaries), exit code 143."""


@contextlib.contextmanager
def sigterm_as_interrupt():
    """Within the block, SIGTERM raises :class:`Terminated` in the main thread (as SIGINT raises
    KeyboardInterrupt), so a terminated command cleans up like an interrupted one.  Only where
    SIGTERM has its default action (a host program's own handler is left alone)."""
    main = threading.current_thread() is threading.main_thread()
    if not main or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def handler(signum, frame):
        raise Terminated()

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


class UsageError(Exception):
    """The command line itself is wrong (exit code 2)."""


class InputError(Exception):
    """An input file or value is unusable (exit code 3)."""


@dataclass
class Environment:
    """The streams a command talks to; tests pass StringIO objects."""

    stdout: IO[str] = field(default_factory=lambda: sys.stdout)
    stderr: IO[str] = field(default_factory=lambda: sys.stderr)

    @property
    def interactive(self) -> bool:
        """True when stderr is a terminal (progress bars are shown only then)."""
        isatty = getattr(self.stderr, "isatty", None)
        return bool(isatty and isatty())

    def print(self, *parts, **kw) -> None:
        print(*parts, file=self.stdout, **kw)


def report_error(exc: BaseException, env: Environment) -> int:
    message = " ".join(str(exc).split()) or type(exc).__name__
    env.stderr.write(f"markerfill: error: {message}\n")
    if isinstance(exc, UsageError):
        return ExitStatus.USAGE
    from ..io import FormatError  # here, not at import: `markerfill --help` needs no numpy
    from ..trial import TrialError

    if isinstance(exc, (InputError, FormatError, TrialError, ValueError, KeyError, OSError)):
        return ExitStatus.BAD_INPUT
    return ExitStatus.FAILED


def progress(iterable=None, *, env: Environment, total=None, desc: str = "", unit: str = "it"):
    """A tqdm progress bar on stderr when it is a terminal, silent otherwise."""
    from tqdm.auto import tqdm

    return tqdm(iterable, total=total, desc=desc, unit=unit, file=env.stderr,
                disable=not env.interactive, dynamic_ncols=True, leave=False)
