"""Many trials at once: local processes or a dask.distributed cluster, one code path.

A batch is planned in the calling process (which files, where each output goes, which are
already done), then one task per trial is submitted to an executor; both executors hand back
futures and results stream back as tasks finish.  Each task loads its trial (and its training
partners), fills it, and writes the output itself (atomically, through :func:`markerfill.save`),
so only a small :class:`TrialResult` travels back.  A task never raises: a bad trial becomes a
``failed`` result with a one-line reason and the batch goes on.

Resuming follows from the skip rule: a trial whose output exists and is not older than its
input is ``skipped`` unless ``force`` is set, so re-running an interrupted batch redoes only
what is missing.

With a Dask cluster the workers read inputs and write outputs by path: every worker must see
the same file system paths as the submitting process.
"""

from __future__ import annotations

import contextlib
import csv
import glob
import importlib
import io
import json
import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
import warnings
from collections import OrderedDict
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import as_completed as _cf_as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

from .io import FORMATS

__all__ = [
    "Job",
    "TrialResult",
    "BatchPlan",
    "LocalExecutor",
    "BLAS_THREAD_VARS",
    "DaskExecutor",
    "find_trials",
    "plan_batch",
    "assign_session_partners",
    "run_batch",
    "fill_one",
    "write_summary",
    "carry_forward",
    "SUMMARY_FIELDS",
]

_GLOB_CHARS = set("*?[")


# -- records ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Job:
    """One trial to fill: paths, method, options; small and picklable (it travels to workers).

    ``max_gap`` is in frames (int), or in seconds as a string ending in "s" (e.g. "0.5s"),
    converted with each trial's own frame rate.
    """

    input: Path
    output: Path
    method: str = "lwpca"
    options: dict = field(default_factory=dict)
    max_gap: int | str | None = None
    edge: str | None = None
    train: tuple[Path, ...] = ()
    markers: tuple[str, ...] | None = None
    #: reader options for every trial read (``zero_is_missing``)
    read_options: dict = field(default_factory=dict)


@dataclass
class TrialResult:
    """What happened to one trial (one row of the summary).  ``seconds`` is wall time in the
    worker for load + fill + save; ``cpu_seconds`` the CPU time of the worker thread over the
    same span (helper threads, e.g. BLAS, not counted); ``fill_seconds`` the method's own time."""

    input: str
    output: str
    status: str  # "ok", "skipped", "failed"
    reason: str = ""
    gaps: int | None = None
    filled: int | None = None
    left: int | None = None
    frames_filled: int | None = None
    method: str = ""
    seconds: float | None = None
    cpu_seconds: float | None = None
    fill_seconds: float | None = None
    train: int = 0
    notes: list[str] = field(default_factory=list)

    def row(self) -> dict:
        d = asdict(self)
        d["notes"] = "; ".join(self.notes)
        return d


#: columns of the CSV summary, in order
SUMMARY_FIELDS = [
    "input", "output", "status", "reason", "gaps", "filled", "left", "frames_filled",
    "method", "seconds", "cpu_seconds", "fill_seconds", "train", "notes",
]


@dataclass
class BatchPlan:
    """The jobs to run and the trials already done (skipped), in input order."""

    jobs: list[Job]
    skipped: list[TrialResult]
    root: Path  # the folder whose layout the outputs mirror
    order: list[str] = field(default_factory=list)  # every input, in the order found

    @property
    def total(self) -> int:
        return len(self.jobs) + len(self.skipped)


# -- finding trials and planning ------------------------------------------------------------
def _has_glob(text: str) -> bool:
    return any(c in text for c in _GLOB_CHARS)


def _glob_base(pattern: str) -> Path:
    """The folder part of a glob pattern before its first wildcard component."""
    parts = Path(pattern).parts
    base: list[str] = []
    for part in parts[:-1]:
        if _has_glob(part):
            break
        base.append(part)
    return Path(*base) if base else Path(".")


def _is_trial_file(path: Path, extensions: set[str]) -> bool:
    return path.is_file() and path.suffix.lower() in extensions and not path.name.startswith(".")


def _inside(path: Path, folder: Path | None) -> bool:
    if folder is None:
        return False
    try:
        path.resolve().relative_to(folder.resolve())
        return True
    except ValueError:
        return False


def find_trials(
    inputs: Sequence[str | os.PathLike],
    *,
    extensions: Iterable[str] | None = None,
    exclude: str | os.PathLike | None = None,
) -> tuple[list[Path], Path]:
    """Trial files named by ``inputs`` and the folder whose layout outputs mirror.

    Each input is a file, a folder (searched recursively for files with a known extension;
    hidden files are ignored) or a glob pattern (``**`` recurses).  Files under ``exclude``
    (the output folder) are ignored.  The mirrored folder is the deepest folder common to the
    inputs (a folder counts itself, a file its parent, a pattern its literal leading folder).
    Raises FileNotFoundError for an input that names nothing.
    """
    exts = {e.lower() if e.startswith(".") else "." + e.lower() for e in (extensions or FORMATS)}
    excl = Path(exclude) if exclude is not None else None
    found: list[Path] = []
    roots: list[Path] = []
    for item in inputs:
        text = os.fspath(item)
        path = Path(text)
        if path.is_dir():
            roots.append(path)
            hits = _search(path, exts)
        elif path.is_file():
            roots.append(path.parent)
            hits = [path]
        elif _has_glob(text):
            roots.append(_glob_base(text))
            hits = []
            for match in sorted(Path(p) for p in glob.glob(text, recursive=True)):
                hits.extend(_search(match, exts) if match.is_dir() else [match] if _is_trial_file(match, exts) else [])
        else:
            raise FileNotFoundError(f"{text}: no such file or folder")
        if not path.is_file():  # a file named explicitly is taken whatever its folder
            hits = [p for p in hits if not _inside(p, excl)]
        found.extend(hits)
    unique = list(OrderedDict.fromkeys(p.resolve() for p in found))
    if roots:
        root = Path(os.path.commonpath([str(r.resolve()) for r in roots]))
    else:
        root = Path(".").resolve()
    return unique, root


def _search(folder: Path, exts: set[str]) -> list[Path]:
    """Trial files below ``folder`` (recursively), hidden files and folders left out."""
    return sorted(p for p in folder.rglob("*") if _is_trial_file(p, exts) and not _hidden_below(p, folder))


def _hidden_below(path: Path, folder: Path) -> bool:
    """True if some folder between ``folder`` and ``path`` is hidden (``.git``, ``.cache``)."""
    return any(part.startswith(".") for part in path.relative_to(folder).parts[:-1])


def _output_path(path: Path, root: Path, outdir: Path, fmt: str | None) -> Path:
    rel = path.relative_to(root)
    out = outdir / rel
    if fmt:
        out = out.with_suffix(fmt)
    return out


def normalise_format(fmt: str | None) -> str | None:
    """``"c3d"`` or ``".C3D"`` -> ``".c3d"``; None stays None; unknown formats are a ValueError."""
    if fmt is None:
        return None
    ext = fmt.lower() if fmt.startswith(".") else "." + fmt.lower()
    if ext not in FORMATS:
        raise ValueError(f"unknown output format {fmt!r} (known: {', '.join(e[1:] for e in FORMATS)})")
    return ext


def is_up_to_date(input_path: Path, output_path: Path) -> bool:
    """True if the output exists and is not older than the input (the skip rule)."""
    try:
        return output_path.stat().st_mtime_ns >= input_path.stat().st_mtime_ns
    except FileNotFoundError:
        return False


def plan_batch(
    inputs: Sequence[str | os.PathLike],
    outdir: str | os.PathLike,
    *,
    method: str = "lwpca",
    options: dict | None = None,
    max_gap: int | str | None = None,
    edge: str | None = None,
    markers: Sequence[str] | None = None,
    fmt: str | None = None,
    force: bool = False,
    extensions: Iterable[str] | None = None,
    read_options: dict | None = None,
) -> BatchPlan:
    """Find the trials, map each to its output under ``outdir`` and apply the skip rule.

    Raises FileNotFoundError (an input names nothing, or no trial file found) and ValueError
    (two inputs would write the same output, or an output would overwrite its input).
    """
    outdir = Path(outdir).resolve()
    fmt = normalise_format(fmt)
    files, root = find_trials(inputs, extensions=extensions, exclude=outdir)
    if not files:
        raise FileNotFoundError(f"no trial files ({', '.join(sorted(extensions or FORMATS))}) found in {', '.join(map(str, inputs))}")
    jobs: list[Job] = []
    skipped: list[TrialResult] = []
    seen: dict[Path, Path] = {}
    inputs = file_ids(files)
    for path in files:
        out = _output_path(path, root, outdir, fmt)
        if out in seen:
            raise ValueError(f"{path} and {seen[out]} would both be written to {out}")
        hit = names_an_input(out, inputs)
        if hit is not None:
            raise OverwriteError(f"{out}: the output of {path} would overwrite the input {hit} "
                                 "(choose another output folder)")
        seen[out] = path
        if not force and is_up_to_date(path, out):
            skipped.append(TrialResult(str(path), str(out), "skipped", "output is up to date (--force to redo)", method=method))
        else:
            jobs.append(Job(path, out, method, dict(options or {}), max_gap, edge,
                            markers=None if markers is None else tuple(markers),
                            read_options=dict(read_options or {})))
    return BatchPlan(jobs, skipped, root, [str(p) for p in files])


class OverwriteError(ValueError):
    """An output (or summary) path names an input file: a usage error."""


def file_ids(paths: Iterable[Path]) -> dict:
    """{resolved path or (st_dev, st_ino): the input}, to recognise an input through any link."""
    ids: dict = {}
    for p in paths:
        ids[Path(p).resolve()] = p
        try:
            st = os.stat(p)
            ids[(st.st_dev, st.st_ino)] = p
        except OSError:
            pass
    return ids


def names_an_input(path: Path, inputs: dict) -> Path | None:
    """The input (from :func:`file_ids`) that ``path`` names (same resolved path, or the same
    file through a symbolic or hard link), else None."""
    path = Path(path)
    if path.resolve() in inputs:
        return inputs[path.resolve()]
    try:
        st = os.stat(path)
    except OSError:
        return None
    return inputs.get((st.st_dev, st.st_ino))


def session_key(trial) -> frozenset[str]:
    """The marker set of a trial: its labelled marker names without subject prefix."""
    return frozenset(n for n, ok in zip(trial.names, trial.fillable) if ok)


def read_marker_set(path: Path) -> tuple[str, frozenset[str] | None, str]:
    """Task: (path, marker set, "") or (path, None, reason) when the file cannot be read."""
    try:
        trial = _load_cached(Path(path))
        return str(path), session_key(trial), ""
    except Exception as exc:  # noqa: BLE001 - a bad file is reported, never raised
        return str(path), None, _one_line(exc)


def assign_session_partners(
    jobs: Sequence[Job], marker_sets: dict[Path, frozenset[str]], max_train: int | None = None
) -> list[Job]:
    """Give each job the other trials of its folder with the same marker set as training.

    ``marker_sets`` maps every readable input (skipped ones included) to its marker set;
    trials missing from it (unreadable) train nobody.  With ``max_train``, a trial keeps the
    ``max_train`` partners nearest to it in the folder's name order (trials of a session are
    usually numbered in the order they were recorded), the earlier one first on a tie.
    """
    groups: dict[tuple[Path, frozenset[str]], list[Path]] = {}
    for path, key in marker_sets.items():
        groups.setdefault((Path(path).parent, key), []).append(Path(path))
    for members in groups.values():
        members.sort()
    out = []
    for job in jobs:
        key = marker_sets.get(job.input)
        if key is None:
            out.append(job)
            continue
        members = groups[(job.input.parent, key)]
        me = members.index(job.input)
        others = [i for i in range(len(members)) if i != me]
        if max_train is not None:
            others = sorted(sorted(others, key=lambda i: (abs(i - me), i))[:max_train])
        out.append(replace(job, train=tuple(members[i] for i in others)))
    return out


# -- the task ---------------------------------------------------------------------------------
_CACHE: "OrderedDict[tuple[str, int], object]" = OrderedDict()
_CACHE_SIZE = 32  # trials kept per worker process (training partners are read many times)
_CACHE_LOCK = threading.Lock()  # Dask workers run tasks in threads


def _load_cached(path: Path, *, store: bool = True, **read_options):
    """``markerfill.load`` through a small per-process cache keyed by path and mtime.

    Training partners and scanned trials are stored (a session's trials are read many times);
    a trial read only to be filled is taken from the cache if there, never stored, so that a
    long-lived worker does not hold (or serve from memory) every trial it ever filled.
    Callers never modify the trial (``fill`` works on a copy), so sharing it is safe."""
    from .io import load

    key = (str(path), path.stat().st_mtime_ns, tuple(sorted(read_options.items())))
    with _CACHE_LOCK:
        if key in _CACHE:
            _CACHE.move_to_end(key)
            return _CACHE[key]
    trial = load(path, **read_options)
    if store:
        with _CACHE_LOCK:
            _CACHE[key] = trial
            while len(_CACHE) > _CACHE_SIZE:
                _CACHE.popitem(last=False)
    return trial


def _resolve_max_gap(max_gap, rate: float) -> int | None:
    """Frames from an int (frames) or a string "N" (frames) / "Xs" (seconds at ``rate`` Hz)."""
    if max_gap is None or isinstance(max_gap, int):
        return max_gap
    text = str(max_gap).strip().lower()
    if text.endswith("s"):
        seconds = float(text[:-1])
        return max(1, int(round(seconds * rate)))
    return int(text)


def _one_line(exc: BaseException) -> str:
    """One line saying why: ValueErrors (FormatError, TrialError, bad parameters) speak for
    themselves; other exceptions are prefixed with their type."""
    text = " ".join(str(exc).split())
    if not text:
        return type(exc).__name__
    return text if isinstance(exc, ValueError) else f"{type(exc).__name__}: {text}"


def fill_one(job: Job) -> TrialResult:
    """Task: load, fill and save one trial.  Never raises: failures become a result."""
    from .filling import fill
    from .io import save
    from .io._registry import format_for

    t0, c0 = time.perf_counter(), time.thread_time()
    result = TrialResult(str(job.input), str(job.output), "failed", method=job.method, train=len(job.train))
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            trial = _load_cached(Path(job.input), store=False, **job.read_options)
            train = [_load_cached(Path(p), **job.read_options) for p in job.train]
            max_gap = _resolve_max_gap(job.max_gap, trial.rate)
            filled, report = fill(trial, job.method, train, max_gap=max_gap, edge=job.edge,
                                  markers=None if job.markers is None else list(job.markers), **job.options)
            out = Path(job.output)
            format_for(out)  # an unknown output format fails before any folder is made
            out.parent.mkdir(parents=True, exist_ok=True)
            save(filled, out, unchanged=report.frames_filled == 0)  # nothing filled: a C3D is copied, checked
        result.status = "ok"
        result.method = report.method  # (a "default" job: the method it stood for on this trial)
        result.gaps, result.filled = report.n_gaps, report.n_filled
        result.left, result.frames_filled = report.n_left, report.frames_filled
        result.fill_seconds = round(report.seconds, 4)
        result.notes = list(dict.fromkeys([*report.notes, *(_one_line_text(w.message) for w in caught)]))
    except Exception as exc:  # noqa: BLE001 - one bad trial never stops the batch
        reason = _one_line(exc)
        prefix = f"{job.input}: "
        result.reason = reason[len(prefix):] if reason.startswith(prefix) else reason  # the row names the file
        if os.environ.get("MARKERFILL_BATCH_TRACEBACK"):
            result.notes.append(traceback.format_exc())
    result.seconds = round(time.perf_counter() - t0, 4)
    result.cpu_seconds = round(time.thread_time() - c0, 4)
    return result


def _one_line_text(message) -> str:
    return " ".join(str(message).split())


# -- executors --------------------------------------------------------------------------------
#: thread-count variables of the BLAS/OpenMP libraries, read once when a library loads
BLAS_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")

#: glibc's allocator settings for local workers (read once, at a process's start; other C
#: libraries ignore them): blocks up to 64 MiB come from the heap and up to 256 MiB of freed heap
#: is kept, instead of every array above ~128 KiB being mapped, zeroed by the kernel and unmapped
#: again.  A worker allocates and frees the same sizes trial after trial, so this saves the page
#: faults: 8-11 % more trials per minute on the 14 shared R-gapped trials (docs/speed.md, sixth
#: stop).  The peak memory is unchanged; a worker keeps up to that much of it between trials.
ALLOCATOR_VARS = {"MALLOC_MMAP_THRESHOLD_": str(64 << 20), "MALLOC_TRIM_THRESHOLD_": str(256 << 20)}


@contextlib.contextmanager
def _environment(values: dict[str, str]):
    """Set environment variables for the processes started inside the block (and restore)."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


#: libraries markerfill imports inside functions (start-up, issue 15), imported by the fork server
#: once so that each worker does not import them again in its first trial
LAZY_LIBRARIES = ("scipy.sparse.csgraph", "scipy.spatial.transform", "scipy.spatial.distance",
                  "scipy.cluster.hierarchy", "scipy.interpolate", "scipy.linalg")


def _start_context():
    """forkserver where the platform has it (fresh, thread-safe workers forked from a server
    that has markerfill, its methods and the libraries they import imported), else spawn.  Not fork: the workers must be
    started in their own environment (BLAS threads) and forking a process with threads (a
    Dask client, a GUI) is unsafe."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        modules = {__name__, "markerfill.filling", "markerfill.io"}
        modules.update(f"markerfill.io.{m}" for m in FORMATS.values())
        # the method modules are imported by the server itself (_import_methods_in_server, when it
        # imports this module), not here: the owner never needs them all (0.5-0.8 s of every start)
        ctx.set_forkserver_preload(sorted(modules) + list(LAZY_LIBRARIES))  # an absent library is skipped
        return ctx
    return multiprocessing.get_context("spawn")


#: set while a pool starts: the pid of the process that owns the pool (see _die_with_parent)
_PARENT_VAR = "MARKERFILL_POOL_PARENT"


def _set_parent_death_signal(sig: int = signal.SIGKILL) -> bool:
    """Ask Linux to send ``sig`` to this process when its parent dies (prctl PR_SET_PDEATHSIG)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(1, int(sig), 0, 0, 0) == 0  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return False


def _watch_parent(pid: int, interval_s: float = 0.5) -> None:
    """A daemon thread that ends this process as soon as process ``pid`` is gone (works where
    prctl does not: other systems, or a parent that is not the owner, as for forkserver workers)."""
    from .io._registry import pid_alive

    def watch():
        while True:
            time.sleep(interval_s)
            if not pid_alive(pid):
                os._exit(1)

    threading.Thread(target=watch, name="markerfill-parent-watch", daemon=True).start()


def _worker_init(owner: int, initializer: Callable | None, initargs: tuple,
                 blas_threads: int | None = None, allocator: bool = False) -> None:
    """Initializer of every local worker: die with the batch's main process (SIGKILL or
    SIGTERM of it must leave no worker behind), leave Ctrl-C to the main process (which
    lets running trials finish and says so in the summary), take the pool's BLAS threads and
    allocator settings (:func:`_apply_settings`), then the user's initializer."""
    from .io._registry import pid_alive

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _set_parent_death_signal()  # our parent: the forkserver (or the owner itself under spawn)
    if not pid_alive(owner):
        os._exit(1)
    _watch_parent(owner)
    _apply_settings(blas_threads, allocator)
    if initializer is not None:
        initializer(*initargs)


def _apply_settings(blas_threads: int | None, allocator: bool) -> None:
    """This worker's BLAS/OpenMP threads (``blas_threads``, None: as they are) and glibc's
    allocator settings (:data:`ALLOCATOR_VARS`, where ``allocator``), set at run time.  The
    environment a pool gives its workers reaches them through the fork server, which is started
    once per process, with the first pool's environment: a later pool with other settings (more
    BLAS threads) gets its own only this way."""
    if blas_threads is not None:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=blas_threads)  # (kept for the process: not used as a context)
    if allocator and sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None)
            # mallopt(M_MMAP_THRESHOLD = -3, ...), mallopt(M_TRIM_THRESHOLD = -1, ...): what the
            # variables set at a process's start; a C library other than glibc has no mallopt
            libc.mallopt(-3, int(ALLOCATOR_VARS["MALLOC_MMAP_THRESHOLD_"]))
            libc.mallopt(-1, int(ALLOCATOR_VARS["MALLOC_TRIM_THRESHOLD_"]))
        except (OSError, AttributeError):
            pass


def _die_with_parent() -> None:
    """Run on import: in a forkserver (or spawned worker) started by a LocalExecutor, whose
    owner's pid is in the environment, ask for SIGKILL when that parent dies."""
    owner = os.environ.get(_PARENT_VAR)
    if owner and owner.isdigit() and int(owner) == os.getppid():
        _set_parent_death_signal()
        if os.getppid() != int(owner):  # the parent died before the request took hold
            os._exit(1)


def _import_methods_in_server() -> None:
    """Run on import, in a fork server (or spawned worker) started by a LocalExecutor (found as
    :func:`_die_with_parent` finds it): import every method module once, so that the workers
    forked from it have them all, and numba's kernels where installed.  A module that fails to
    import is skipped here (the server must run): a trial that asks for its method fails, naming
    the error."""
    owner = os.environ.get(_PARENT_VAR)
    if not (owner and owner.isdigit() and int(owner) == os.getppid()):
        return
    from .methods.base import _method_modules

    for name in _method_modules():
        try:
            importlib.import_module(f"{__package__}.methods.{name}")
        except Exception:  # noqa: BLE001 - said by the trials that use it
            pass
    # numba's kernels (the ``fast`` extra), loaded once here for every worker (~0.5 s, once per
    # batch): the acceptance step's kernels, which give NumPy's bits, then serve every trial; a
    # fill's own choice of lwpca's path is unchanged (decided per fill, :mod:`.methods.lwpca.kernels`)
    with contextlib.suppress(Exception):
        from . import exact_kernels
        from .methods.lwpca import kernels

        kernels.load()
        exact_kernels.warm()  # (numba's machinery and their machine code loaded once, here)


class LocalExecutor:
    """Local worker processes (concurrent.futures.ProcessPoolExecutor).

    Parameters
    ----------
    workers : number of processes (default: the cores this process may use).
    blas_threads : threads each worker's BLAS/OpenMP libraries may use (default 1, as Dask's
        worker processes do: with one process per core, more threads only oversubscribe the
        cores; on a busy machine a multi-threaded BLAS was measured 7x slower for pca-r2).
        None leaves the environment as it is; variables the user set are never overridden.
    allocator : give the workers :data:`ALLOCATOR_VARS` (glibc's allocator keeps the memory it
        reuses trial after trial; default True). False, or either variable set by the user,
        leaves the allocator's settings as they are (but for workers forked from a fork server
        that an earlier pool of the same process started with them: glibc's settings cannot be
        given back).  Both settings are given to the workers' environment and again at run time
        (the fork server keeps the environment of the first pool of a process).
    initializer, initargs : run in each worker at start (e.g. import a module that registers
        a method of one's own: workers are fresh processes, they do not inherit run-time
        registrations of the parent).
    """

    def __init__(self, workers: int | None = None, *, blas_threads: int | None = 1, allocator: bool = True,
                 initializer: Callable | None = None, initargs: tuple = ()):
        self.workers = workers or default_workers()
        self.blas_threads = blas_threads
        self.allocator = allocator
        self.initializer, self.initargs = initializer, tuple(initargs)
        self._pool: ProcessPoolExecutor | None = None

    @property
    def description(self) -> str:
        return f"{self.workers} local process{'es' if self.workers != 1 else ''}"

    def _allocator_wanted(self) -> bool:
        """Whether the workers get :data:`ALLOCATOR_VARS`: asked for, and neither variable set by the user."""
        return self.allocator and not any(k in os.environ for k in ALLOCATOR_VARS)

    def _worker_env(self) -> dict[str, str]:
        env = {_PARENT_VAR: str(os.getpid())}
        if self._allocator_wanted():
            env.update(ALLOCATOR_VARS)
        if self.blas_threads is None:
            return env
        return {**env, **{k: str(self.blas_threads) for k in BLAS_THREAD_VARS if k not in os.environ}}

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            # (the settings again at run time, where the user set none of their variables)
            blas = self.blas_threads if not any(k in os.environ for k in BLAS_THREAD_VARS) else None
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=_start_context(),
                                             initializer=_worker_init,
                                             initargs=(os.getpid(), self.initializer, self.initargs, blas,
                                                       self._allocator_wanted()))
        return self._pool

    def terminate(self) -> None:
        """Stop at once: kill the worker processes (a second Ctrl-C), drop the pool."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        for proc in list(getattr(pool, "_processes", {}).values()):
            with contextlib.suppress(Exception):
                proc.kill()
        with contextlib.suppress(Exception):
            pool.shutdown(wait=False, cancel_futures=True)

    def submit(self, fn: Callable, *args):
        pool = self._get_pool()
        with _environment(self._worker_env()):  # workers (and a forkserver) start inside submit
            return pool.submit(fn, *args)

    def as_completed(self, futures) -> Iterator:
        return _cf_as_completed(futures)

    def restart(self) -> None:
        """Replace a pool broken by a dying worker process."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = None

    def cancel(self, futures) -> None:
        for f in futures:
            f.cancel()

    def wait_running(self, futures) -> list:
        """Wait for the futures not cancelled (running ones finish); those that gave a result."""
        from concurrent.futures import wait

        live = [f for f in futures if not f.cancelled()]
        wait(live)
        return [f for f in live if not f.cancelled() and f.exception() is None]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class DaskExecutor:
    """A dask.distributed cluster: a scheduler address, or a ``Client`` the caller owns."""

    def __init__(self, scheduler, *, timeout: float = 10.0):
        try:
            from dask.distributed import Client
        except ImportError as exc:  # the optional extra
            raise ImportError(
                "distributed runs need dask.distributed: pip install 'markerfill[dask]'"
            ) from exc
        if isinstance(scheduler, Client):
            self.client, self._owned = scheduler, False
        else:
            try:
                self.client = Client(scheduler, timeout=timeout, set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise ConnectionError(f"cannot reach the Dask scheduler at {scheduler}: {_one_line(exc)}") from exc
            self._owned = True

    @property
    def workers(self) -> int:
        info = self.client.scheduler_info()
        return sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()) or 1

    @property
    def description(self) -> str:
        return f"Dask scheduler {self.client.scheduler.address} ({self.workers} worker threads)"

    def submit(self, fn: Callable, *args):
        return self.client.submit(fn, *args, pure=False)

    def as_completed(self, futures) -> Iterator:
        from dask.distributed import as_completed

        return iter(as_completed(list(futures), loop=self.client.loop))  # our client, not a default one

    def cancel(self, futures) -> None:
        self.client.cancel(list(futures))

    def close(self) -> None:
        if self._owned:
            self.client.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def default_workers() -> int:
    """The number of cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


# -- running ----------------------------------------------------------------------------------
def _stream(executor, fn: Callable, items: Sequence, on_crash: Callable) -> Iterator[tuple[object, object]]:
    """Submit one task per item and yield (item, result) as tasks finish.

    Tasks whose worker process died (BrokenProcessPool: a crash in native code, out of
    memory) are submitted once more to a fresh pool; those broken again run one at a time,
    so that only the trial that kills its worker is reported, through
    ``on_crash(item, reason)``, which makes its result.
    """
    pending = list(items)
    for _attempt in range(2):
        if not pending:
            return
        futures = {executor.submit(fn, item): item for item in pending}
        broken = []
        try:
            for fut in executor.as_completed(futures):
                item = futures[fut]
                try:
                    res = fut.result()
                except BrokenProcessPool:
                    broken.append(item)
                    continue
                except Exception as exc:  # noqa: BLE001 - e.g. a Dask worker killed
                    res = on_crash(item, _one_line(exc))
                yield item, res
        except BaseException as exc:  # interrupted, or the consumer stopped: drop what has not started
            executor.cancel(futures)
            try:  # trials already running finish (and are written): they are done, not interrupted
                late = getattr(executor, "wait_running", lambda fs: [])(futures)
            except BaseException:  # a second Ctrl-C (or SIGTERM): stop now
                getattr(executor, "terminate", lambda: None)()
                raise
            exc.finished = [(futures[f], f.result()) for f in late]
            raise
        if broken:
            executor.restart()
        pending = broken
    for item in pending:  # isolate the culprit(s)
        fut = executor.submit(fn, item)
        try:
            res = fut.result()
        except BrokenProcessPool:
            executor.restart()
            res = on_crash(item, "the worker process died while filling this trial")
        except Exception as exc:  # noqa: BLE001
            res = on_crash(item, _one_line(exc))
        yield item, res


def run_batch(
    plan: BatchPlan,
    executor,
    *,
    train_from_session: bool = False,
    max_train: int | None = None,
    on_result: Callable[[TrialResult], None] | None = None,
    on_scan: Callable[[int, int], None] | None = None,
) -> list[TrialResult]:
    """Run the plan's jobs on ``executor`` and return every trial's result, in input order.

    ``max_train`` caps each trial's session partners (see :func:`assign_session_partners`).
    ``on_result`` is called with each result as it arrives (skipped ones first);
    ``on_scan(done, total)`` as each file is read when ``train_from_session`` needs the
    marker sets first (that scan runs on the same executor).  If interrupted, the results so
    far stay in ``plan``'s order in the exception's ``results`` attribute.
    """
    results: dict[str, TrialResult] = {}
    for r in plan.skipped:
        results[r.input] = r
        if on_result:
            on_result(r)

    def crashed(job: Job, reason: str) -> TrialResult:
        return TrialResult(str(job.input), str(job.output), "failed", reason, method=job.method, train=len(job.train))

    jobs = list(plan.jobs)
    try:
        if train_from_session and jobs:
            jobs = _scan_partners(plan, jobs, executor, results, on_result, on_scan, max_train)
        for job, res in _stream(executor, fill_one, _largest_first(jobs), crashed):
            results[str(job.input)] = res
            if on_result:
                on_result(res)
    except BaseException as exc:
        for job, res in getattr(exc, "finished", []):
            if isinstance(job, Job) and isinstance(res, TrialResult):
                results[str(job.input)] = res
        exc.results = [results[k] for k in plan.order if k in results]
        raise
    return [results[k] for k in plan.order if k in results]


def _largest_first(jobs: Sequence[Job]) -> list[Job]:
    """The jobs in the order they are submitted: largest input file first (ties in plan order),
    so that the last trials to start are short ones and no worker waits long at the end of a
    batch for one big trial (results are still returned in the plan's order)."""
    def size(job: Job) -> int:
        try:
            return os.stat(job.input).st_size
        except OSError:
            return 0

    return sorted(jobs, key=lambda j: -size(j))


def _scan_partners(plan, jobs, executor, results, on_result, on_scan, max_train=None) -> list[Job]:
    """Read the marker set of every trial in the folders of the jobs; unreadable trials fail."""
    folders = {j.input.parent for j in jobs}
    to_scan = [j.input for j in jobs] + [Path(r.input) for r in plan.skipped if Path(r.input).parent in folders]
    if on_scan:
        on_scan(0, len(to_scan))
    sets: dict[Path, frozenset[str]] = {}
    reasons: dict[Path, str] = {}

    def scan_crashed(path, reason):
        return str(path), None, reason

    for done, (path, (_, key, reason)) in enumerate(_stream(executor, read_marker_set, to_scan, scan_crashed), 1):
        if on_scan:
            on_scan(done, len(to_scan))
        if key is None:
            reasons[Path(path)] = reason
        else:
            sets[Path(path)] = key
    runnable = []
    for job in jobs:
        if job.input in reasons:
            res = TrialResult(str(job.input), str(job.output), "failed", reasons[job.input], method=job.method)
            results[str(job.input)] = res
            if on_result:
                on_result(res)
        else:
            runnable.append(job)
    return assign_session_partners(runnable, sets, max_train)


# -- summary ----------------------------------------------------------------------------------
def counts(results: Iterable[TrialResult]) -> dict[str, int]:
    out = {"ok": 0, "skipped": 0, "failed": 0}
    for r in results:
        out[r.status] = out.get(r.status, 0) + 1
    return out


def carry_forward(results: Sequence[TrialResult], previous: str | os.PathLike) -> list[TrialResult]:
    """Skipped trials take their numbers (gaps, filled, left, seconds...) from a previous JSON
    summary, when it lists the same output as ``ok``; so a resumed batch's summary is complete.
    An unreadable previous summary is ignored."""
    try:
        doc = json.loads(Path(previous).read_text(encoding="utf-8"))
        before = {t["output"]: t for t in doc.get("trials", [])
                  if t.get("status") == "ok" or (t.get("status") == "skipped" and t.get("gaps") is not None)}
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return list(results)
    out = []
    keep = ("gaps", "filled", "left", "frames_filled", "method", "seconds", "cpu_seconds", "fill_seconds",
            "train", "notes")
    for r in results:
        old = before.get(r.output)
        if r.status == "skipped" and old is not None:
            r = replace(r, **{k: old[k] for k in keep if k in old},
                        reason="output is up to date (--force to redo); numbers from the run that wrote it")
        out.append(r)
    return out


def write_summary(results: Sequence[TrialResult], path: str | os.PathLike, *, meta: dict | None = None) -> Path:
    """Write the summary as CSV or JSON (by ``path``'s extension), atomically."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".csv":
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=SUMMARY_FIELDS, lineterminator="\n")
        writer.writeheader()
        for r in results:
            writer.writerow({k: ("" if v is None else v) for k, v in r.row().items()})
        text = buf.getvalue()
    elif ext == ".json":
        doc = dict(meta or {})
        doc["counts"] = counts(results)
        doc["trials"] = [asdict(r) for r in results]
        text = json.dumps(doc, indent=2) + "\n"
    else:
        raise ValueError(f"{path}: a summary is written as .csv or .json")
    path.parent.mkdir(parents=True, exist_ok=True)
    from .io._registry import atomic_write_text

    return atomic_write_text(path, text)


_die_with_parent()
_import_methods_in_server()
