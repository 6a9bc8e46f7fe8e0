"""Run the benchmark: trials x scenarios x settings x methods, through ``markerfill.fill``.

Every fill goes through :func:`markerfill.fill` with the method's default edge policy, so the
benchmark measures exactly what a user gets.  Methods that do not use training data get no
training windows (they see the gappy window alone in every setting).

Work is split into cells (file, scenario, setting); a cell's trials run in order in one process,
which loads each file once (a per-process cache).  ``workers > 1`` runs cells in a process pool;
rows come back in the serial order, and the error figures are identical to a serial run.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from ..filling import fill
from ..io import FORMATS, load
from ..methods.base import FillMethod, method_class
from ..trial import Trial
from . import protocol
from .metrics import METRICS, PLAUSIBILITY, errors, plausibility

__all__ = [
    "COLUMNS",
    "BenchResult",
    "run",
    "run_benchmark",
    "default_data_dir",
    "discover",
    "load_truth",
    "rebuild_case",
    "load_result",
    "QUICK",
    "REAL_GAP_TRIALS",
    "default_conformance_dir",
    "real_gap_files",
]

#: columns of trials.csv, in order
COLUMNS = ("file", "scenario", "setting", "method", "trial", "seed", *METRICS, "seconds",
           "missing", "unfilled", *PLAUSIBILITY, "error")

#: the --quick subset: small, fast, still covering the three gap families and two settings
QUICK = {
    "files": ("cmu/85_12.c3d", "hdm05/HDM_mm_01-02_03_120.c3d"),
    "scenarios": ("S1", "M3", "F3"),
    "settings": ("within", "self"),
    "trials": 3,
    "methods": ("linear", "pchip", "spline", "pca-r2", "lowrank"),
}


#: shared trials with real gaps, for scenario T (PROTOCOL.md v2): (folder, path inside it)
REAL_GAP_TRIALS = (
    ("data", "gait/Eb015pr.c3d"),
    ("conformance", "c3d-org/sample09/PlugInC3D.c3d"),
    ("conformance", "c3d-org/sample04/sub_labels.c3d"),
    ("conformance", "c3d-org/sample02/pc_real.c3d"),
    ("conformance", "c3d-org/sample10/TYPE-2.C3D"),
)


def default_conformance_dir() -> Path:
    """$MARKERFILL_CONFORMANCE, else ``../shared/conformance`` relative to the current folder."""
    return Path(os.environ.get("MARKERFILL_CONFORMANCE", Path("..") / "shared" / "conformance"))


def real_gap_files(data: str | os.PathLike | None = None,
                   conformance: str | os.PathLike | None = None) -> tuple[list[Path], list[str]]:
    """The :data:`REAL_GAP_TRIALS` that exist here, and a line for each one that does not."""
    roots = {"data": Path(data) if data is not None else default_data_dir(),
             "conformance": Path(conformance) if conformance is not None else default_conformance_dir()}
    found, absent = [], []
    for root, rel in REAL_GAP_TRIALS:
        p = roots[root] / rel
        (found if p.is_file() else absent).append(p if p.is_file() else f"{p} not found")
    return found, absent


def default_data_dir() -> Path:
    """$MARKERFILL_DATA, else ``../shared/data`` relative to the current folder."""
    return Path(os.environ.get("MARKERFILL_DATA", Path("..") / "shared" / "data"))


def discover(folder: Path) -> list[Path]:
    """Every trial file (a known extension) under ``folder``, sorted by relative path."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted((p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in FORMATS),
                  key=lambda p: p.relative_to(folder).as_posix())


def _file_key(path: Path, data: Path | None) -> str:
    """The file's path relative to the data folder (``/``-separated), else relative to the folder
    above it (``conformance/c3d-org/...`` for the shared conformance files), else its name."""
    if data is not None:
        for root in (Path(data), Path(data).parent):
            try:
                return Path(path).resolve().relative_to(root.resolve()).as_posix()
            except ValueError:
                pass
    return Path(path).name


def load_truth(path: Path) -> Trial:
    """A trial as ground truth: in mm, labelled markers only (HDM05 ``*0 *1 *2`` dropped)."""
    trial = load(path).in_mm()
    trial = trial.select_markers(np.flatnonzero(trial.fillable))
    trial.source = None
    return trial


_CACHE: dict[str, Trial] = {}


def _cached(path: str) -> Trial:
    if path not in _CACHE:
        _CACHE[path] = load_truth(Path(path))
    return _CACHE[path]


@dataclass
class BenchResult:
    """What :func:`run_benchmark` returns: rows of trials.csv plus what was skipped and how."""

    rows: list[dict]
    skipped: list[protocol.Skip]
    seed: int
    trials: int
    files: list[str]
    scenarios: list[str]
    settings: list[str]
    methods: list[str]
    paths: dict[str, str] = field(default_factory=dict)  # file key -> path (partners included)
    specs: list = field(default_factory=list)  # (label, method, options) as run


def _method_specs(methods, method_options) -> list[tuple[str, str | FillMethod, dict]]:
    """(label, method name or instance, options) per method, in the order given."""
    method_options = dict(method_options or {})
    if methods is None:
        from ..methods import available_methods

        methods = list(available_methods())
    if isinstance(methods, str):
        methods = [m.strip() for m in methods.split(",") if m.strip()]
    items = list(methods.items()) if isinstance(methods, Mapping) else [
        (m if isinstance(m, str) else m.name, m) for m in methods
    ]
    specs = []
    for label, m in items:
        if isinstance(m, str):
            if m != "default":  # ("default": lwpca, or auto on a short heavily gapped trial)
                method_class(m)  # unknown names fail now, before any work
            specs.append((label, m, dict(method_options.get(label, {}))))
        elif isinstance(m, FillMethod):
            m.validate()
            specs.append((label, m, {}))
        else:
            raise TypeError(f"a method is a registered name or a FillMethod instance, got {m!r}")
    labels = [s[0] for s in specs]
    if len(set(labels)) != len(labels):
        raise ValueError(f"two methods with the same label in {labels}: give a dict label -> method")
    return specs


def _uses_training(m: str | FillMethod) -> bool:
    if isinstance(m, str) and m == "default":
        return True  # (lwpca and auto both learn)
    return (m if isinstance(m, FillMethod) else method_class(m)).uses_training


def _run_one(case: protocol.Case, label: str, m, options: dict) -> dict:
    row = {"file": case.file, "scenario": case.scenario, "setting": case.setting, "method": label,
           "trial": case.index, "seed": case.seed}
    train = case.training if _uses_training(m) else []
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a method's warnings would repeat for every trial
            filled, report = fill(case.gappy, method=m, train=train, **options)
    except Exception as exc:  # noqa: BLE001 - a failing method is a result, reported per row
        row.update(errors(np.full(case.truth.shape, np.nan), case.truth, case.mask))
        row.update(dict.fromkeys(PLAUSIBILITY, 0))
        row.update(seconds=float("nan"), error=f"{type(exc).__name__}: {' '.join(str(exc).split())}")
        return row
    row.update(errors(filled.positions, case.truth, case.mask))
    row.update(plausibility(filled.positions, case.gappy.positions))
    row.update(seconds=float(report.seconds), error="")
    return row


def _run_cell(task: dict) -> list[dict]:
    """All trials of one (file, scenario, setting) cell, every method on each trial."""
    truth = _cached(task["path"])
    partners = {k: _cached(p) for k, p in task["partners"].items()}
    rows = []
    for index, seed in zip(task["indices"], task["seeds"]):
        case = protocol.make_case(truth, task["file"], task["scenario"], task["setting"], index,
                                  seed, partners)
        for label, m, options in task["methods"]:
            rows.append(_run_one(case, label, m, options))
    return rows


def _groups(paths: list[Path], keys: list[str], truths: dict[str, Trial]) -> dict[str, list[str]]:
    """file key -> partner keys: same data folder and the same set of marker labels."""
    sig = {k: (k.rsplit("/", 1)[0] if "/" in k else "", frozenset(truths[k].names)) for k in keys}
    return {k: [o for o in keys if o != k and sig[o] == sig[k]] for k in keys}


def run_benchmark(
    files: Sequence[str | os.PathLike] | None = None,
    *,
    data: str | os.PathLike | None = None,
    scenarios: Sequence[str] | str | None = None,
    settings: Sequence[str] | str | None = None,
    methods=None,
    method_options: Mapping[str, dict] | None = None,
    trials: int = 50,
    seed: int = 0,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> BenchResult:
    """Run the protocol and return every row plus the skipped cells.

    Parameters
    ----------
    files : trial files; None = every trial under ``data``.  A name relative to ``data`` works.
    data : the shared trials folder (default $MARKERFILL_DATA, else ../shared/data).  Partners
        for ``cross`` are looked up among ``files`` and every trial under ``data``.
    scenarios, settings : subsets (lists or comma-separated); None = all.
    methods : names, FillMethod instances, or a dict label -> name/instance; None = all registered.
    method_options : label -> keyword options for methods given by name (for tuning).
    trials : trials per cell (50 in the protocol); seed : the base seed (see protocol.trial_seed).
    workers : processes; 1 runs in this process.
    progress : called as ``progress(done_trials, total_trials)`` after each cell.
    """
    data = Path(data) if data is not None else default_data_dir()
    scenarios = _as_list(scenarios, protocol.SCENARIOS, "scenario")
    settings = _as_list(settings, protocol.SETTINGS, "setting")
    if isinstance(trials, bool) or not isinstance(trials, (int, np.integer)) or trials < 1:
        raise ValueError(f"trials must be a whole number >= 1, got {trials!r}")
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be a whole number >= 1, got {workers!r}")
    specs = _method_specs(methods, method_options)

    if files is None:
        paths = discover(data)
        if not paths:
            raise ValueError(f"no trial files under {data} (give FILES or --data, or set MARKERFILL_DATA)")
    else:
        paths = []
        for f in files:
            p = Path(f)
            if not p.exists() and (data / p).exists():
                p = data / p
            if not p.exists():
                raise ValueError(f"{f}: no such trial file")
            paths.append(p)
    keys = [_file_key(p, data) for p in paths]
    pool_paths = {k: p for k, p in zip(keys, paths)}
    for p in discover(data):  # partner candidates for cross
        pool_paths.setdefault(_file_key(p, data), p)
    if "cross" not in settings:
        pool_paths = {k: pool_paths[k] for k in keys}
    truths = {k: _cached(str(p)) for k, p in pool_paths.items()}
    partners = _groups(list(pool_paths), list(pool_paths), truths)

    real_missing = {k: int(np.isnan(truths[k].positions).any(axis=2).sum()) for k in keys}
    tasks, skipped = [], []
    for key in keys:
        n = truths[key].n_frames
        for scenario in scenarios:
            for setting in settings:
                if scenario in protocol.WHOLE_TRIAL_SCENARIOS and setting != "self" and "self" in settings:
                    continue  # R and T are defined with self training only; they run once, under self
                reason = protocol.cell_skip_reason(n, scenario, setting, len(partners[key]),
                                                   real_missing[key])
                if reason:
                    skipped.append(protocol.Skip(key, scenario, setting, reason))
                    continue
                indices = list(range(trials))
                tasks.append({
                    "file": key, "path": str(pool_paths[key]), "scenario": scenario, "setting": setting,
                    "indices": indices,
                    "seeds": [protocol.trial_seed(seed, key, scenario, setting, i) for i in indices],
                    "partners": {k: str(pool_paths[k]) for k in partners[key]} if setting == "cross" else {},
                    "methods": specs,
                })

    total = sum(len(t["indices"]) for t in tasks)
    rows: list[dict] = []
    done = 0
    if workers == 1 or len(tasks) <= 1:
        from threadpoolctl import threadpool_limits

        # one BLAS thread, as in the worker processes: the same figures serial or parallel,
        # and no oversubscription of small eigenproblems
        with threadpool_limits(limits=1, user_api="blas"):
            for t in tasks:
                rows.extend(_run_cell(t))
                done += len(t["indices"])
                if progress:
                    progress(done, total)
    else:
        # the batch runner's worker pool: fresh processes with one BLAS thread each (with a
        # process per core, more threads only oversubscribe; measured several times slower)
        from ..batch import LocalExecutor

        with LocalExecutor(min(workers, len(tasks))) as ex:
            futures = [ex.submit(_run_cell, t) for t in tasks]
            position = {f: i for i, f in enumerate(futures)}
            results: list[list[dict] | None] = [None] * len(tasks)
            for f in ex.as_completed(futures):
                i = position[f]
                results[i] = f.result()
                done += len(tasks[i]["indices"])
                if progress:
                    progress(done, total)
        for cell_rows in results:
            rows.extend(cell_rows)
    return BenchResult(rows, skipped, int(seed), int(trials), keys, list(scenarios), list(settings),
                       [s[0] for s in specs], {k: str(p) for k, p in pool_paths.items()}, specs)


def rebuild_case(result: BenchResult, row: dict) -> protocol.Case:
    """The exact benchmark trial behind one row of ``result`` (same windows, same gaps)."""
    key = row["file"]
    partners = {}
    if row["setting"] == "cross":
        truths = {k: _cached(p) for k, p in result.paths.items()}
        partners = {k: truths[k] for k in _groups(list(truths), list(truths), truths)[key]}
    return protocol.make_case(_cached(result.paths[key]), key, row["scenario"], row["setting"],
                              int(row["trial"]), int(row["seed"]), partners)


def load_result(out_dir: str | os.PathLike, data: str | os.PathLike | None = None) -> BenchResult:
    """A finished run read back from ``out_dir/trials.csv`` (for plots and reports; methods by
    name with default parameters)."""
    import csv

    data = Path(data) if data is not None else default_data_dir()
    rows = []
    with open(Path(out_dir) / "trials.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            for k in (*METRICS, "seconds"):
                r[k] = float(r[k])
            for k in ("trial", "seed", "missing", "unfilled", *PLAUSIBILITY):
                r[k] = int(r.get(k) or 0)  # plausibility columns are absent from v1 runs
            rows.append(r)
    if not rows:
        raise ValueError(f"{out_dir}/trials.csv has no rows")
    first = lambda key: list(dict.fromkeys(r[key] for r in rows))  # noqa: E731
    paths = {_file_key(p, data): str(p) for p in discover(data)}
    methods = first("method")
    specs = [(m, m, {}) for m in methods]
    seeds = {r["seed"] for r in rows if r["trial"] == 0}
    trials = max(r["trial"] for r in rows) + 1
    base = next((s for s in range(1000) if any(
        protocol.trial_seed(s, rows[0]["file"], rows[0]["scenario"], rows[0]["setting"], 0) == x for x in seeds)), -1)
    return BenchResult(rows, [], base, trials, first("file"), first("scenario"), first("setting"), methods,
                       paths, specs)


def run(files=None, **kwargs) -> list[dict]:
    """Run the protocol and return the rows of trials.csv (dicts keyed by :data:`COLUMNS`).

    Same arguments as :func:`run_benchmark`.  Example, tuning a method on held-out seeds::

        rows = markerfill.bench.run(["cmu/135_02.c3d"], scenarios="M3", settings="within",
                                    methods={"a": "lwpca", "b": LWPCA(sigma=50)}, trials=10, seed=1)
    """
    return run_benchmark(files, **kwargs).rows


def _as_list(value, allowed, what: str) -> list[str]:
    if value is None:
        return list(allowed)
    if isinstance(value, str):
        value = [v.strip() for v in value.split(",") if v.strip()]
    value = list(value)
    bad = [v for v in value if v not in allowed]
    if bad or not value:
        raise ValueError(f"unknown {what} {', '.join(map(repr, bad)) or '(none given)'} (known: {', '.join(allowed)})")
    return value
