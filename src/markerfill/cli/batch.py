"""``markerfill batch INPUTS... -o OUTDIR``: fill whole sessions on local processes or on Dask.

Parsing and printing only; the work is :mod:`markerfill.batch`.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import time
from pathlib import Path

from ._common import Environment, ExitStatus, InputError, Terminated, UsageError, progress

HELP = "fill many trials (files, folders, glob patterns) on local processes or a Dask cluster"
DESCRIPTION = (
    "Fill every trial named by INPUTS (files; folders, searched recursively for .c3d/.trc/.csv/"
    ".npz files; glob patterns, quoted, ** recurses) and write each one under OUTDIR, mirroring "
    "the input folders below their common folder. One bad trial never stops the batch: it is "
    "reported and the exit code is 1. A trial whose output is not older than its input is "
    "skipped (--force redoes it), so re-running an interrupted batch resumes it. A summary "
    "(CSV and JSON) lists every trial."
)
EPILOG = """examples:
  markerfill batch session/ -o filled/
  markerfill batch 'data/**/*.c3d' -o filled/ --train-from-session --workers 2
  markerfill batch session/ -o filled/ --scheduler tcp://host:8786"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", metavar="INPUTS", nargs="+", help="trial files, folders or glob patterns")
    parser.add_argument("-o", "--output", metavar="OUTDIR", required=True, help="folder for the filled trials")
    parser.add_argument("--method", metavar="NAME", help="fill method (default: lwpca if available, else pchip)")
    parser.add_argument("--max-gap", metavar="FRAMES", type=int,
                        help="longest gap to fill, in frames; longer gaps stay missing (default: no limit)")
    parser.add_argument("--edge", choices=("leave", "hold", "extrapolate"),
                        help="gaps touching the first or last frame (default: the method's own)")
    parser.add_argument("--markers", metavar="LABEL,...",
                        help="fill only these markers (comma-separated labels; default: all labelled markers)")
    parser.add_argument("--option", metavar="KEY=VALUE", action="append", default=[],
                        help="a method parameter (repeatable), as for 'markerfill fill'")
    parser.add_argument("--train-from-session", action="store_true",
                        help="train each trial on the other trials of its folder with the same marker set")
    parser.add_argument("--max-train", metavar="N", type=int,
                        help="with --train-from-session: at most N partners per trial, the nearest "
                             "in the folder's name order (default: all)")
    parser.add_argument("--workers", metavar="N", type=int,
                        help="local worker processes (default: the number of cores)")
    parser.add_argument("--blas-threads", metavar="N", type=int, default=1,
                        help="threads for numerical libraries in each local worker (default 1: one "
                             "process per core; variables like OMP_NUM_THREADS that you set win)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="run on a dask.distributed cluster (e.g. tcp://host:8786); "
                             "needs 'markerfill[dask]' and the same paths on every worker")
    parser.add_argument("--force", action="store_true", help="redo trials whose output is up to date")
    parser.add_argument("--format", metavar="EXT", help="output format (c3d, trc, csv, npz; default: the input's)")
    parser.add_argument("--ext", metavar="EXT,...",
                        help="only inputs with these extensions when searching folders and patterns")
    parser.add_argument("--summary", metavar="PATH", action="append", default=[],
                        help="summary file, .csv or .json (repeatable; default: OUTDIR/batch-summary.csv and .json)")
    parser.add_argument("-q", "--quiet", action="store_true", help="print nothing but failures and errors")
    parser.add_argument("--keep-zeros", action="store_true",
                        help="keep samples that are exactly (0, 0, 0) as observed (default: read as missing)")


def _executor(args):
    from ..batch import DaskExecutor, LocalExecutor

    if args.scheduler:
        if args.workers is not None:
            raise UsageError("--workers is for local processes: the Dask cluster decides its workers")
        try:
            return DaskExecutor(args.scheduler)
        except ImportError as exc:
            raise UsageError(f"--scheduler: {exc}") from None
        except ConnectionError as exc:
            raise InputError(str(exc)) from None
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if args.blas_threads < 1:
        raise UsageError(f"--blas-threads must be >= 1, got {args.blas_threads}")
    return LocalExecutor(args.workers, blas_threads=args.blas_threads)


def _summary_paths(args, outdir: Path) -> list[Path]:
    paths = [Path(p) for p in args.summary] or [outdir / "batch-summary.csv", outdir / "batch-summary.json"]
    for p in paths:
        if p.suffix.lower() not in (".csv", ".json"):
            raise UsageError(f"--summary {p}: a summary is written as .csv or .json")
    return paths


def run(args: argparse.Namespace, env: Environment) -> int:
    from ..batch import OverwriteError, file_ids, names_an_input, normalise_format, plan_batch
    from .fill import default_method, make_method, parse_options

    options = parse_options(args.option)
    # no --method (and no --option): each trial gets its default (lwpca, or auto on a short heavily
    # gapped trial: markerfill.filling.default_method); lwpca stands for it in the summary's settings
    per_trial = not args.method and not options
    method = make_method(args.method or default_method(), options)
    if args.max_gap is not None and args.max_gap < 1:
        raise UsageError(f"--max-gap must be a whole number of frames >= 1, got {args.max_gap}")
    markers = None
    if args.markers is not None:
        markers = [m.strip() for m in args.markers.split(",") if m.strip()]
        if not markers:
            raise UsageError("--markers needs at least one label")
    try:
        fmt = normalise_format(args.format)
    except ValueError as exc:
        raise UsageError(f"--format: {exc}") from None
    extensions = None
    if args.ext:
        try:
            extensions = [normalise_format(e.strip()) for e in args.ext.split(",") if e.strip()]
        except ValueError as exc:
            raise UsageError(f"--ext: {exc}") from None
    outdir = Path(args.output)
    if outdir.exists() and not outdir.is_dir():
        raise InputError(f"-o {outdir}: exists and is not a folder")
    summaries = _summary_paths(args, outdir)
    from ._load import read_options

    try:
        plan = plan_batch(args.inputs, outdir, method="default" if per_trial else method.name,
                          options={} if per_trial else method.get_params(),
                          max_gap=args.max_gap, edge=args.edge, markers=markers, fmt=fmt,
                          force=args.force, extensions=extensions,
                          read_options=read_options(args))
    except (FileNotFoundError, OverwriteError) as exc:
        raise UsageError(str(exc)) from None
    except ValueError as exc:
        raise InputError(str(exc)) from None
    inputs = file_ids(Path(p) for p in plan.order)
    for path in summaries:
        hit = names_an_input(path, inputs)
        if hit is not None:
            raise UsageError(f"--summary {path} is the input {hit}: give another path")
    train = args.train_from_session
    if args.max_train is not None and (not train or args.max_train < 1):
        raise UsageError("--max-train N needs --train-from-session and N >= 1")
    if train and not method.uses_training:
        env.stderr.write(f"markerfill: note: method {method.name!r} does not use training data: "
                         "--train-from-session has no effect\n")
        train = False
    executor = _executor(args)  # before anything is written: a bad --scheduler is a usage error
    try:
        return _run(args, env, plan, executor, method, train, outdir, summaries)
    finally:
        executor.close()


def _run(args, env, plan, executor, method, train, outdir, summaries) -> int:
    """Run the planned batch on ``executor``, report progress, write the summaries."""
    from .. import __version__
    from .. import batch as _batch
    from ..batch import TrialResult, carry_forward, counts, write_summary

    outdir.mkdir(parents=True, exist_ok=True)

    started = _dt.datetime.now(_dt.timezone.utc)
    t0 = time.perf_counter()
    meta = {
        "markerfill": __version__,
        "started": started.isoformat(timespec="seconds"),
        "inputs": list(args.inputs),
        "output": str(outdir),
        "root": str(plan.root),
        # (no --method: each trial's default, lwpca or auto, named in its row)
        "method": method.name if args.method or args.option else "default",
        "params": {k: v for k, v in method.get_params().items() if isinstance(v, (bool, int, float, str, type(None)))},
        "max_gap": args.max_gap,
        "edge": args.edge or method.default_edge,
        "train_from_session": train,
        "max_train": args.max_train,
        "executor": executor.description,
    }
    tally = {"ok": 0, "skipped": 0, "failed": 0}
    bar = progress(env=env, total=plan.total, desc="batch", unit="trial")
    scan_bar = None

    def on_scan(done: int, total: int) -> None:
        nonlocal scan_bar
        if scan_bar is None:
            scan_bar = progress(env=env, total=total, desc="reading marker sets", unit="trial")
        scan_bar.update(done - scan_bar.n)

    def on_result(res: TrialResult) -> None:
        tally[res.status] += 1
        if res.status == "failed":
            bar.write(f"failed: {res.input}: {res.reason}", file=env.stderr)
        bar.set_postfix(ordered_dict={"ok": tally["ok"], "failed": tally["failed"], "skipped": tally["skipped"]},
                        refresh=False)
        bar.update(1)

    interrupted = None
    try:
        results = _batch.run_batch(plan, executor, train_from_session=train, max_train=args.max_train,
                                   on_result=on_result, on_scan=on_scan)
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (Terminated): trials that finished are done
        interrupted = exc
        results = _with_unfinished(plan, getattr(exc, "results", []))
    finally:
        bar.close()
        if scan_bar is not None:
            scan_bar.close()
    elapsed = time.perf_counter() - t0
    meta["finished"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    meta["seconds"] = round(elapsed, 3)
    meta["interrupted"] = interrupted is not None
    if interrupted is not None:
        meta["signal"] = "SIGTERM" if isinstance(interrupted, Terminated) else "SIGINT"
    for path in summaries:  # numbers of skipped trials come from the previous summary
        if path.suffix.lower() == ".json" and path.is_file():
            results = carry_forward(results, path)
    for path in summaries:
        write_summary(results, path, meta=meta)
    if interrupted is not None:
        raise interrupted
    c = counts(results)
    if not args.quiet:
        done = c["ok"] + c["failed"]
        rate = f" ({60.0 * done / elapsed:.1f} trials/min)" if done and elapsed > 0 else ""
        env.print(f"{plan.total} trials: {c['ok']} ok, {c['skipped']} skipped, {c['failed']} failed "
                  f"in {elapsed:.1f} s on {meta['executor']}{rate}")
        env.print("summary: " + ", ".join(map(str, summaries)))
    return ExitStatus.FAILED if c["failed"] else ExitStatus.OK


def _with_unfinished(plan, finished):
    """Every trial of the plan: the finished results, then 'failed: interrupted' rows."""
    from ..batch import TrialResult

    have = {r.input: r for r in finished}
    out = []
    jobs = {str(j.input): j for j in plan.jobs}
    for key in plan.order:
        if key in have:
            out.append(have[key])
        elif key in jobs:
            j = jobs[key]
            out.append(TrialResult(key, str(j.output), "failed", "interrupted before it finished", method=j.method))
    return out
