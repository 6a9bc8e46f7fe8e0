"""The ``markerfill`` command: argument parsing and printing only.

Each subcommand is one module in this package (discovered automatically) defining::

    HELP = "one line for --help"
    def add_arguments(parser: argparse.ArgumentParser) -> None
    def run(args: argparse.Namespace, env: Environment) -> int

Every command runs with one BLAS/OpenMP thread unless ``--threads N`` or ``$MARKERFILL_THREADS``
says otherwise (0 = the libraries' own default).

Exit codes (see :class:`ExitStatus`): 0 success, 1 some work failed (batch), 2 usage error,
3 bad input, 130 interrupted (SIGINT), 143 terminated (SIGTERM, handled like SIGINT).  Known errors become one line on stderr; ``--traceback`` shows
the Python traceback instead.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import pkgutil
import re
import sys
from pathlib import Path

from ._common import Environment, ExitStatus, Terminated, UsageError, report_error, sigterm_as_interrupt

__all__ = ["main", "program", "build_parser", "Environment", "ExitStatus"]


#: ``HELP = "..."`` / ``NAME = "..."`` on one line of a command module (a plain literal, no
#: backslash): read from its source without importing it
_LITERAL_LINE = re.compile(r"""^(HELP|NAME)[ \t]*=[ \t]*(["'])([^"'\\\n]*)\2[ \t]*$""", re.MULTILINE)
_ASSIGNED = re.compile(r"^(HELP|NAME)\b", re.MULTILINE)
_INDEX: dict[str, tuple[str, str]] | None = None


def _index() -> dict[str, tuple[str, str]]:
    """Command name -> (module name, HELP line), read from the modules' source: a command's
    module is imported only when that command runs (start-up, issue 15).  A module whose
    ``HELP`` (or ``NAME``) the scan cannot read as one plain literal is imported to ask it."""
    global _INDEX
    if _INDEX is None:
        out = {}
        for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
            if info.name.startswith("_"):
                continue
            folder = Path(getattr(info.module_finder, "path", ""))
            source = folder / info.name / "__init__.py" if info.ispkg else folder / f"{info.name}.py"
            try:
                text = source.read_text(encoding="utf-8")
            except OSError:
                text = ""
            found = {m.group(1): m.group(3) for m in _LITERAL_LINE.finditer(text)}
            if "HELP" not in found or set(_ASSIGNED.findall(text)) - set(found):
                module = importlib.import_module(f"{__name__}.{info.name}")
                found = {"HELP": module.HELP, "NAME": getattr(module, "NAME", info.name)}
            out[found.get("NAME", info.name)] = (info.name, found["HELP"])
        _INDEX = out
    return _INDEX


def _commands() -> dict:
    """Command name -> its module, every module imported (completion scripts, tests)."""
    return {name: importlib.import_module(f"{__name__}.{module}") for name, (module, _) in _index().items()}


class _Formatter(argparse.HelpFormatter):
    """Wraps descriptions as usual but keeps an ``examples:`` epilog line by line."""

    def _fill_text(self, text, width, indent):
        if text.startswith("examples:"):
            return "".join(indent + line + "\n" for line in text.splitlines())
        return super()._fill_text(text, width, indent)


#: environment variable with the default thread count of every command (issue 10, item 5)
THREADS_VAR = "MARKERFILL_THREADS"


def _thread_count(option: int | None) -> int:
    """Threads for the numerical libraries: ``--threads``, else $MARKERFILL_THREADS, else 1.

    One thread by default: markerfill's linear algebra is small matrices, where BLAS threads
    cost more than they give, and several processes (batch workers, other users) share the
    cores; under load a multi-threaded BLAS was 8x slower (issue 10)."""
    if option is None:
        text = os.environ.get(THREADS_VAR, "").strip()
        if not text:
            return 1
        try:
            option = int(text)
        except ValueError:
            raise UsageError(f"${THREADS_VAR} must be a whole number of threads >= 0, got {text!r}") from None
    if option < 0:
        raise UsageError(f"--threads / ${THREADS_VAR} must be >= 0 (0 = the libraries' default), got {option}")
    return option


@contextlib.contextmanager
def blas_threads(n: int):
    """Limit the BLAS/OpenMP thread pools of this process to ``n`` inside the block (0 = no limit)."""
    if n == 0:
        yield
        return
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=n):
        yield


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # usage errors: one line, exit code 2
        raise UsageError(f"{self.prog}: {message}")


class _VersionAction(argparse.Action):
    """``--version``: the version is looked up when asked for (importlib.metadata costs ~15 ms)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="show program's version number and exit"):
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from .. import __version__

        parser._print_message(f"markerfill {__version__}\n", sys.stdout)
        parser.exit()


#: what ``build_parser`` gets to build every command's options
ALL = "*"


def build_parser(command: str | None = ALL) -> argparse.ArgumentParser:
    """The command line's parser.  ``command``: the one command whose module is imported and
    whose options are added (None: none; :data:`ALL`, the default: every command).  Every
    command is listed either way, with its HELP line (``markerfill --help`` is the same)."""
    parser = _Parser(
        prog="markerfill",
        description="Recover missing markers in motion-capture trials (C3D, TRC, CSV, NPZ).",
        epilog="examples:\n  markerfill demo\n  markerfill fill markerfill-demo-gappy.c3d -o filled.c3d\n"
               "  markerfill inspect filled.c3d\n  markerfill COMMAND --help",
        formatter_class=_Formatter,
    )
    parser.add_argument("--version", action=_VersionAction)
    parser.add_argument("--traceback", action="store_true", help="show the Python traceback on errors")
    parser.add_argument("--threads", metavar="N", type=int, default=None,
                        help="threads of the numerical libraries (BLAS, OpenMP) in this process; 0 = "
                             f"their own default (default: ${THREADS_VAR} if set, else 1)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (module_name, help_) in _index().items():
        if command != ALL and name != command:
            # listed, not built: should argparse still pick it, program() builds it and parses again
            p = sub.add_parser(name, help=help_, add_help=False)
            p.add_argument("_rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
            p.set_defaults(_run=None)
            continue
        module = importlib.import_module(f"{__name__}.{module_name}")
        p = sub.add_parser(name, help=module.HELP, description=getattr(module, "DESCRIPTION", module.HELP),
                           epilog=getattr(module, "EPILOG", None), formatter_class=_Formatter)
        p.add_argument("--traceback", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
        p.add_argument("--threads", metavar="N", type=int, default=argparse.SUPPRESS, help=argparse.SUPPRESS)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def _chosen_command(argv: list[str]) -> str | None:
    """The command ``argv`` names: its first word that is not an option (nor the value of
    ``--threads``, however abbreviated), if it is a command's name; else None."""
    names = _index()
    skip = False
    for word in argv:
        if skip:
            skip = False
        elif word == "--":
            continue
        elif word.startswith("-"):
            skip = word.startswith("--th") and "--threads".startswith(word)  # its value follows
        else:
            return word if word in names else None
    return None


def program(argv: list[str] | None = None, env: Environment | None = None) -> int:
    """Run the command line in-process and return the exit status (tests call this)."""
    env = env or Environment()
    argv = sys.argv[1:] if argv is None else list(argv)
    traceback_wanted = "--traceback" in argv
    try:
        parser = build_parser(_chosen_command(argv))  # only the command that runs is imported
        args = parser.parse_args(argv)
        if getattr(args, "_run", False) is None:  # argparse chose a command the scan did not see
            parser = build_parser()
            args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            parser.print_help(env.stdout)
            return ExitStatus.USAGE
        with sigterm_as_interrupt(), blas_threads(_thread_count(getattr(args, "threads", None))):
            return int(args._run(args, env))
    except SystemExit as exc:  # --help / --version
        return int(exc.code or 0)
    except KeyboardInterrupt as exc:
        if isinstance(exc, Terminated):
            env.stderr.write("markerfill: terminated\n")
            return ExitStatus.TERMINATED
        env.stderr.write("markerfill: interrupted\n")
        return ExitStatus.INTERRUPTED
    except BrokenPipeError:  # output piped into e.g. `head`, which stopped reading: not an error
        if env.stdout is sys.stdout:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return ExitStatus.OK
    except Exception as exc:  # noqa: BLE001 - every error becomes one line (or a traceback)
        if traceback_wanted:
            raise
        return report_error(exc, env)


def main() -> None:
    sys.exit(program())
