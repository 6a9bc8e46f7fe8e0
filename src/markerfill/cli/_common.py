"""What every subcommand shares: streams, exit codes, one-line errors, progress bars."""

from __future__ import annotations

import enum
import sys
from dataclasses import dataclass, field
from typing import IO

from ..io import FormatError
from ..trial import TrialError


class ExitStatus(enum.IntEnum):
    OK = 0
    FAILED = 1  # some of the work failed (e.g. a batch with bad trials)
    USAGE = 2
    BAD_INPUT = 3
    INTERRUPTED = 130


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
    if isinstance(exc, (InputError, FormatError, TrialError, ValueError, KeyError, OSError)):
        return ExitStatus.BAD_INPUT
    return ExitStatus.FAILED


def progress(iterable=None, *, env: Environment, total=None, desc: str = "", unit: str = "it"):
    """A tqdm progress bar on stderr when it is a terminal, silent otherwise."""
    from tqdm.auto import tqdm

    return tqdm(iterable, total=total, desc=desc, unit=unit, file=env.stderr,
                disable=not env.interactive, dynamic_ncols=True, leave=False)
