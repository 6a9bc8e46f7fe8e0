"""Format registry: extension -> module, plus the error wrapping and atomic save."""

from __future__ import annotations

import errno
import importlib
import inspect
import os
import re
import secrets
import shutil
import stat
import time
import warnings
from pathlib import Path

import numpy as np

from ..trial import Trial, TrialError, missing_mask

__all__ = ["FORMATS", "FormatError", "load", "save", "format_for", "atomic_write_text", "clean_stale_temps",
           "new_temp_path", "readback_mismatch", "samples_mismatch", "bytes_mismatch", "TEMP_PREFIX", "pid_alive", "current_umask"]

#: extension (lower case, with dot) -> module name in this package
FORMATS = {".c3d": "c3d", ".trc": "trc", ".csv": "csv", ".npz": "npz", ".tsv": "qtm"}
# .csv is sniffed by io.csv: Motive and Nexus exports go to io.motive / io.nexus


class FormatError(ValueError):
    """A file could not be read or written; the message names the file and the problem."""


def format_for(path: str | os.PathLike):
    """The format module for ``path``'s extension; an unknown extension is a FormatError."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in FORMATS:
        raise FormatError(f"{path}: unknown file format {ext or '(no extension)'!r} (known: {', '.join(FORMATS)})")
    return importlib.import_module(f"{__package__}.{FORMATS[ext]}")


def load(path: str | os.PathLike, **options) -> Trial:
    """Read a trial; the format follows the extension.  Errors name the file."""
    path = Path(path)
    module = format_for(path)
    if not path.exists():
        raise FormatError(f"{path}: no such file")
    if path.is_dir():
        raise FormatError(f"{path}: is a folder, not a trial file")
    if path.stat().st_size == 0:
        raise FormatError(f"{path}: file is empty")
    _check_options(module, path, options)
    try:
        trial = module.read(path, **options)
    except FormatError:
        raise
    except (TrialError, ValueError, KeyError, IndexError, OSError, RuntimeError, EOFError) as exc:
        raise FormatError(f"{path}: {_one_line(exc)}") from exc
    trial.source = path
    return trial


def save(trial: Trial, path: str | os.PathLike, *, overwrite: bool = True, verify: bool = True,
         unchanged: bool = False) -> Path:
    """Write a trial atomically and verified; returns the path written.

    The file is written under its own name in a hidden folder of the destination folder
    (``.markerfill-tmp-<pid>-<random>/``: :func:`new_temp_path`; stale ones are removed by
    :func:`clean_stale_temps`), read back and compared with ``trial`` (shape, which samples are missing, observed values to the
    format's precision: see :func:`readback_mismatch`), and only then renamed over ``path``.
    A mismatch, a short write or a full disk is a FormatError and nothing reaches ``path``.

    ``path`` a symbolic link: the link's target is replaced (the link stays a link).  A new
    file gets the mode the umask gives (0666 & ~umask); a file replaced keeps its mode.

    ``unchanged=True``: ``trial`` should hold the samples it was read with (``fill`` found
    nothing to fill).  A format whose writer keeps its source's bytes (C3D:
    ``source_bytes(trial)``, which checks the trial's metadata and that those bytes hold its
    samples by the read-back's rule) then writes the bytes as they were read, which is what its
    writer would give, and the read-back compares the file written with them byte for byte.
    Other formats, or a trial whose samples or metadata are not its source's, are written as usual.
    """
    path = Path(path)
    module = format_for(path)
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise FormatError(f"{path}: folder {folder} does not exist")
    if path.exists() and not overwrite:
        raise FormatError(f"{path}: exists (not overwritten)")
    try:
        mode = stat.S_IMODE(os.stat(target).st_mode)
    except FileNotFoundError:
        mode = 0o666 & ~current_umask()
    clean_stale_temps(folder)
    tmp = None
    try:
        tmp = new_temp_path(folder, path.name)
        source = module.source_bytes(trial) if unchanged and hasattr(module, "source_bytes") else None
        with warnings.catch_warnings(record=True) as caught:  # said after success only, naming path
            warnings.simplefilter("always")
            if source is not None:
                tmp.write_bytes(source)
            else:
                module.write(trial, tmp)
        _sync(tmp)
        if os.stat(tmp).st_size == 0:
            raise FormatError(f"{path}: cannot write: the file written is empty; nothing was written")
        if verify:
            problem = bytes_mismatch(tmp, source) if source is not None else readback_mismatch(module, trial, tmp)
            if problem:
                raise FormatError(f"{path}: cannot write: the file written does not read back as the trial "
                                  f"({problem}); nothing was written")
        os.chmod(tmp, mode)
        os.replace(tmp, target)
        _discard(tmp)
        tmp = None
        for w in caught:
            warnings.warn(str(w.message), w.category, stacklevel=2)
    except BaseException as exc:
        if tmp is not None:
            _discard(tmp)
        if isinstance(exc, (FormatError, KeyboardInterrupt)):
            raise
        if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
            raise FormatError(f"{path}: cannot write: no space left on the device (disk full or quota "
                              f"reached); nothing was written") from exc
        if isinstance(exc, (TrialError, ValueError, KeyError, IndexError, OSError, RuntimeError)):
            raise FormatError(f"{path}: cannot write: {_one_line(exc)}") from exc
        raise
    return path


# -- temporary files -------------------------------------------------------------------------
#: prefix of every temporary file markerfill writes beside an output
TEMP_PREFIX = ".markerfill-tmp-"
#: a temporary file older than this (seconds) is stale even if its process still runs
STALE_AGE_S = 6 * 3600
_TEMP_NAME = re.compile(re.escape(TEMP_PREFIX) + r"(\d+)-[0-9a-f]+(\.[^/]*)?$")


def new_temp_path(folder: Path, name: str) -> Path:
    """Create an empty file ``name`` (mode from the umask) in a new, recognisable hidden folder
    ``folder/.markerfill-tmp-<pid>-<random>/``: writers see the final file name (a TRC header
    names its file), and a rename out of it into ``folder`` is atomic."""
    for _ in range(100):
        box = Path(folder) / f"{TEMP_PREFIX}{os.getpid()}-{secrets.token_hex(4)}"
        try:
            os.mkdir(box, 0o700)
        except FileExistsError:
            continue
        tmp = box / name
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        return tmp
    raise OSError(f"{folder}: cannot create a temporary folder")


def _discard(tmp: Path) -> None:
    """Remove a temporary file's folder and whatever is left in it (one ``rmdir`` when the
    rename has emptied it, the usual case)."""
    try:
        os.rmdir(tmp.parent)
    except OSError:
        shutil.rmtree(tmp.parent, ignore_errors=True)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write a text file (reports, summaries) through a temporary file and a rename."""
    path = Path(path)
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    folder = target.parent if str(target.parent) else Path(".")
    try:
        mode = stat.S_IMODE(os.stat(target).st_mode)
    except FileNotFoundError:
        mode = 0o666 & ~current_umask()
    clean_stale_temps(folder)
    tmp = new_temp_path(folder, path.name)
    try:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    finally:
        _discard(tmp)
    return path


def clean_stale_temps(folder: str | os.PathLike, *, max_age_s: float = STALE_AGE_S) -> list[Path]:
    """Remove markerfill's temporary files in ``folder`` left by killed runs.

    A temporary file is stale when the process named in it (``.markerfill-tmp-<pid>-...``)
    no longer runs on this machine, or when it is older than ``max_age_s`` seconds.  Other
    files are never touched.  Returns the files removed; errors are ignored (a read-only
    folder, a file another run removed first)."""
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    now = time.time()
    for entry in entries:
        if not entry.name.startswith(TEMP_PREFIX):  # most names: no regex (an output folder of a big batch)
            continue
        m = _TEMP_NAME.match(entry.name)
        if not m:
            continue
        pid = int(m.group(1))
        try:
            old = now - entry.stat(follow_symlinks=False).st_mtime > max_age_s
        except OSError:
            continue
        if (pid != os.getpid() and not pid_alive(pid)) or old:
            try:
                if entry.is_dir(follow_symlinks=False):
                    shutil.rmtree(entry.path)
                else:
                    os.unlink(entry.path)
                removed.append(Path(entry.path))
            except OSError:
                pass
    return removed


def pid_alive(pid: int) -> bool:
    """True if process ``pid`` exists (and is not a zombie, on Linux)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[-1].split()[0] != b"Z"
    except (OSError, IndexError):
        return True


def current_umask() -> int:
    """The process umask, read without changing it where possible (thread-safe on Linux)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _sync(path: Path) -> None:
    """Flush ``path`` to the device, so that a full disk shows now, not after the rename."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# -- read-back -------------------------------------------------------------------------------
def bytes_mismatch(path: Path, data: bytes) -> str:
    """Why the file at ``path`` does not hold exactly ``data``, or "" when it does."""
    try:
        got = Path(path).read_bytes()
    except OSError as exc:
        return f"it cannot be read: {_one_line(exc)}"
    if len(got) != len(data):
        return f"{len(got)} bytes read back, {len(data)} written"
    if got != data:
        return "its bytes differ from those written"
    return ""


def readback_mismatch(module, trial: Trial, path: Path) -> str:
    """Why the file at ``path`` does not hold ``trial``'s samples, or "" when it does.

    Reads ``path`` back and compares with ``trial.positions``: same shape, the same samples
    missing (NaN), observed values bit for bit.  A format module may offer
    ``read_back_blocks(path)`` (C3D: the file read and parsed once, its point block then decoded
    block by block of frames, compared as it goes, never held whole), or ``read_back(path)``
    (positions, the range its words hold and its tolerances, from one parse: float32 within
    2**-23, int16 words within half a ``POINT:SCALE`` step, a sample beyond the range written as
    missing), else ``read_points(path)``, else the full reader is used.  A sample observed as
    exactly (0, 0, 0) may read back missing (zero-coded gaps)."""
    blocks = getattr(module, "read_back_blocks", None)
    low, high, atol, rtol, got_missing = -np.inf, np.inf, 0.0, 0.0, None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # what the reader notes was said when the input was read
            if blocks is not None:
                back = blocks(path)
            elif hasattr(module, "read_back"):
                back = module.read_back(path)
                got, low, high, atol, rtol = back.positions, back.low, back.high, back.atol, back.rtol
                got_missing = getattr(back, "missing", None)
            elif hasattr(module, "read_points"):
                got = module.read_points(path)
            else:
                got = module.read(path).positions
        if blocks is None:
            got = np.asarray(got, dtype=np.float64)
    except Exception as exc:  # noqa: BLE001 - anything the reader says is the reason
        return f"it cannot be read: {_one_line(exc)}"
    if blocks is not None:
        return _blocks_mismatch(trial, back)
    return samples_mismatch(trial, got, low, high, atol, rtol, got_missing)


def _blocks_mismatch(trial: Trial, back) -> str:
    """:func:`samples_mismatch` of a read-back decoded block by block: ``back.shape`` (the
    positions' shape in the file), ``back.block_frames``, ``back.block(start, stop)`` ->
    (positions, missing) of frames ``start:stop`` from the file, and its range and tolerances.
    The counts of every block add up to the whole file's verdict (each sample's test is its own)."""
    want = np.asarray(trial.positions, dtype=np.float64)
    if tuple(back.shape) != want.shape:
        return f"shape {tuple(back.shape)} read back, {want.shape} written"
    if want.size == 0:
        return ""
    n_bad = n_off = n_both = 0
    for start in range(0, want.shape[0], back.block_frames):
        stop = min(start + back.block_frames, want.shape[0])
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                got, got_missing = back.block(start, stop)
            got = np.asarray(got, dtype=np.float64)
        except Exception as exc:  # noqa: BLE001 - anything the reader says is the reason
            return f"it cannot be read: {_one_line(exc)}"
        bad, off, both = _mismatch_counts(want[start:stop], got, back.low, back.high, back.atol, back.rtol,
                                          got_missing, values=not n_bad)
        n_bad, n_off, n_both = n_bad + bad, n_off + off, n_both + both
    return _verdict(n_bad, n_off, n_both)


def samples_mismatch(trial: Trial, got: np.ndarray, low: float = -np.inf, high: float = np.inf,
                     atol: float = 0.0, rtol: float = 0.0, got_missing: np.ndarray | None = None) -> str:
    """Why positions ``got`` (read back, in the trial's unit) do not hold ``trial``'s samples, or
    "" when they do: :func:`readback_mismatch`'s rule (a sample beyond ``low``..``high`` was
    written as missing; observed values within ``rtol`` relative + ``atol``, else bit for bit).

    ``got_missing``: ``missing_mask(got)`` when the reader has it already (the C3D decoder's
    mask, which is that of the NaNs it wrote into ``got``)."""
    want = np.asarray(trial.positions, dtype=np.float64)
    if got.shape != want.shape:
        return f"shape {got.shape} read back, {want.shape} written"
    if want.size == 0:
        return ""
    return _verdict(*_mismatch_counts(want, got, low, high, atol, rtol, got_missing))


def _verdict(n_bad: int, n_off: int, n_both: int) -> str:
    if n_bad:
        return f"{n_bad} samples missing or present where they should not be"
    if n_off:
        return f"{n_off} of {3 * n_both} coordinates changed"
    return ""


def _mismatch_counts(want: np.ndarray, got: np.ndarray, low: float, high: float, atol: float, rtol: float,
                     got_missing: np.ndarray | None, values: bool = True) -> tuple[int, int, int]:
    """(samples missing or present where they should not be, coordinates changed, samples
    observed in both) of ``got`` against ``want`` (same shape); the coordinates are counted only
    where no sample's missing state is wrong (and ``values``).

    Full passes only for what every sample needs (the range, the two missing masks, one equality
    test per coordinate); the zero-coded exception and the tolerance are looked at only where the
    masks or the values differ (the same counts as testing every sample: an equal value is
    within any tolerance)."""
    with np.errstate(invalid="ignore"):
        # a sample beyond the range the format holds was written as missing
        top, bottom = np.fmax.reduce(want, axis=None), np.fmin.reduce(want, axis=None)  # NaN skipped
        beyond = None
        if bottom < low or top > high:
            beyond = ((want < low) | (want > high)).any(axis=2)
    want_missing = missing_mask(want)
    if got_missing is None:
        got_missing = missing_mask(got)
    if beyond is not None:
        want_missing |= beyond
    differ = np.flatnonzero(want_missing != got_missing)
    if differ.size:
        # only a sample observed as exactly (0, 0, 0) may read back missing (a zero-coded gap)
        zero = ~want_missing.reshape(-1)[differ] & (want.reshape(-1, 3)[differ] == 0.0).all(axis=1)
        n_bad = int(np.count_nonzero(~(zero & got_missing.reshape(-1)[differ])))
        if n_bad:
            return n_bad, 0, 0
    if not values:
        return 0, 0, 0
    both = ~want_missing
    both &= ~got_missing
    unequal = np.flatnonzero(want != got)  # NaN != NaN: missing samples too, dropped next
    unequal = unequal[both.reshape(-1)[unequal // 3]]
    n_off = unequal.size
    if n_off and (rtol or atol):
        # float32 of a float64 lies within half an ulp; int16 words within half a step:
        # |want - got| > rtol |want| + atol (1 + 1e-6)
        w, g = want.reshape(-1)[unequal], got.reshape(-1)[unequal]
        with np.errstate(invalid="ignore"):
            n_off = int(np.count_nonzero(np.abs(w - g) > np.abs(w) * rtol + atol * (1 + 1e-6)))
    return 0, int(n_off), int(np.count_nonzero(both))


def _check_options(module, path: Path, options: dict) -> None:
    """A read option the format does not take is a FormatError (not a TypeError deep inside)."""
    params = inspect.signature(module.read).parameters
    known = [n for n, p in params.items() if p.kind is inspect.Parameter.KEYWORD_ONLY]
    unknown = sorted(set(options) - set(known))
    if unknown:
        takes = ", ".join(known) if known else "no options"
        raise FormatError(f"{path}: option {', '.join(unknown)} is not understood by the {path.suffix.lower()} reader (takes {takes})")


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return " ".join(text.split())
