"""Batch throughput: trials per minute, local processes versus a Dask LocalCluster, 1 and 2 workers.

The shared trials ($MARKERFILL_DATA, default ../shared/data) get scenario-R gaps (PROTOCOL.md:
8 gaps on random markers, lengths log-uniform in [10, 600] frames, about 1 in 10 touching an
edge; seeds from :func:`markerfill.bench.protocol.trial_seed`), ``--copies`` gappy copies per
trial, written to a temporary folder first.  Each configuration (repeated
round-robin, so that load changes spread over all of them) fills that folder into a
fresh output folder through :func:`markerfill.batch.run_batch` (the code path of
``markerfill batch``); the time is wall-clock from submitting the first trial to the last
result, loading and saving included.  A Dask cluster's start-up is timed apart, a local
process pool's start-up is part of its run (as it is for a user; the fork server it forks
from is started once before timing).  "CPU s/trial" is the CPU
time of the worker thread per trial, and "cores used" the CPU seconds of all trials over the
wall time: on a shared machine they tell a lack of CPU (cores used < workers) from a lack of
parallelism.

    python benchmarks/batch_throughput.py                 # pchip (+ lwpca, pca-r2 if registered)
    python benchmarks/batch_throughput.py --methods pchip --copies 2 --repeats 3 --json out.json

Two source trees compared on a shared, busy machine: ``--trees before=OLD/src after=src
--rounds 6`` writes the gappy trials once, then runs this script on each tree in turn (a
fresh process with ``PYTHONPATH`` set to the tree, ``--repeats 1`` on those same trials),
``--rounds`` times alternating, so that load changes hit both trees; the table gives each
tree's median and every run.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import markerfill
from markerfill import batch
from markerfill.bench.protocol import make_case, trial_seed

ROOT = Path(__file__).resolve().parents[1]


def data_dir() -> Path:
    return Path(os.environ.get("MARKERFILL_DATA", ROOT.parent / "shared" / "data"))


def make_gappy_copies(data: Path, folder: Path, copies: int, seed: int, fmt: str) -> list[Path]:
    """Write ``copies`` R-gapped copies of every shared trial under ``folder`` (mm, labelled
    markers only); returns the written paths."""
    written = []
    for src in sorted(data.rglob("*.c3d")):
        key = src.relative_to(data).as_posix()
        truth = markerfill.load(src).in_mm()
        truth = truth.select_markers(list(truth.fillable.nonzero()[0]))
        for k in range(copies):
            case = make_case(truth, key, "R", "self", k, trial_seed(seed, key, "R", "self", k))
            out = folder / src.parent.relative_to(data) / f"{src.stem}_R{k}{fmt}"
            out.parent.mkdir(parents=True, exist_ok=True)
            markerfill.save(case.gappy, out)
            written.append(out)
    return written


def _time_batch(inputs: Path, outdir: Path, method: str, executor) -> tuple[float, float, dict]:
    """Wall seconds of the batch, CPU seconds summed over its trials, and the status counts."""
    plan = batch.plan_batch([inputs], outdir, method=method, force=True)
    t0 = time.perf_counter()
    results = batch.run_batch(plan, executor)
    wall = time.perf_counter() - t0
    cpu = sum(r.cpu_seconds or 0.0 for r in results)
    return wall, cpu, batch.counts(results)


def _burn(n: int) -> float:
    """A fixed amount of pure-Python CPU work (the control: no I/O, no BLAS)."""
    total = 0.0
    for i in range(n):
        total += (i % 7) * 0.5
    return total


def cpu_control(tasks: int = 8, n: int = 3_000_000) -> dict:
    """Seconds for ``tasks`` equal CPU-bound tasks on 1 and on 2 local workers: what share of
    the cores this process gets, whatever markerfill does."""
    out = {}
    for workers in (1, 2):
        with batch.LocalExecutor(workers) as ex:
            ex.submit(_burn, 1).result()  # workers started before timing
            t0 = time.perf_counter()
            for f in [ex.submit(_burn, n) for _ in range(tasks)]:
                f.result()
            out[workers] = round(time.perf_counter() - t0, 3)
    return {"tasks": tasks, "seconds": out, "speedup": round(out[1] / out[2], 2)}


def run(args) -> dict:
    from dask.distributed import Client, LocalCluster

    data = Path(args.data)
    if not data.is_dir():
        sys.exit(f"no shared data at {data} (set MARKERFILL_DATA)")
    methods = args.methods or ["pchip"] + [m for m in ("lwpca", "pca-r2") if m in markerfill.available_methods()]
    work = Path(tempfile.mkdtemp(prefix="markerfill-batch-bench-"))
    gappy = work / "gappy"
    try:
        fmt = ".c3d"
        if args.gappy:  # written before (--trees writes them once for every tree)
            gappy = Path(args.gappy)
            files, _ = batch.find_trials([gappy])
            fmt = files[0].suffix if files else fmt
        else:
            try:
                files = make_gappy_copies(data, gappy, args.copies, args.seed, fmt)
            except markerfill.io.FormatError:  # no C3D writer yet
                fmt = ".npz"
                files = make_gappy_copies(data, gappy, args.copies, args.seed, fmt)
        n = len(files)
        print(f"{n} gappy trials ({args.copies} per shared trial, {fmt}) in {gappy}", file=sys.stderr)
        configs = [("local processes", w) for w in (1, 2)]
        configs += [] if args.local_only else [("dask LocalCluster", w) for w in (1, 2)]
        clusters, startup = {}, {}
        with batch.LocalExecutor(1, blas_threads=args.blas_threads) as ex:  # start the fork server once
            ex.submit(batch.default_workers).result()
        try:
            for kind, workers in configs:  # clusters stay up through all runs
                if kind == "dask LocalCluster":
                    t0 = time.perf_counter()
                    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                           dashboard_address=":0", silence_logs=40)
                    clusters[workers] = (cluster, Client(cluster, set_as_default=False))
                    startup[workers] = time.perf_counter() - t0
            # round-robin: each repeat runs every configuration once, so that a change in the
            # machine's load spreads over all of them instead of favouring the ones run later
            runs: dict[tuple, list[tuple[float, float, dict]]] = {}
            for rep in range(args.repeats):
                for kind, workers in configs:
                    for method in methods:
                        if kind == "local processes":
                            ex = batch.LocalExecutor(workers, blas_threads=args.blas_threads)
                        else:
                            ex = batch.DaskExecutor(clusters[workers][1])
                        with ex:
                            out = work / f"out-{kind[0]}{workers}-{method}-{rep}"
                            wall, cpu, c = _time_batch(gappy, out, method, ex)
                        if c["failed"]:
                            print(f"warning: {c['failed']} trials failed ({kind}, {workers}, {method})", file=sys.stderr)
                        runs.setdefault((kind, workers, method), []).append((wall, cpu, c))
                        print(f"repeat {rep + 1}: {kind:18s} {workers} worker(s) {method:8s} {wall:7.2f} s", file=sys.stderr)
        finally:
            for cluster, client in clusters.values():
                client.close()
                cluster.close()
        control = cpu_control() if args.control else None
        if control:
            print(f"CPU control: {control}", file=sys.stderr)
        rows = []
        for (kind, workers, method), got in runs.items():
            walls = [g[0] for g in got]
            wall, cpu = statistics.median(walls), statistics.median(g[1] for g in got)
            c = got[-1][2]
            rows.append({"executor": kind, "workers": workers, "method": method, "trials": n,
                         "ok": c["ok"], "failed": c["failed"], "seconds": [round(w, 3) for w in walls],
                         "median_s": round(wall, 3), "trials_per_min": round(60.0 * n / wall, 1),
                         "cpu_s": round(cpu, 3), "cpu_per_trial_s": round(cpu / n, 3),
                         "cores_used": round(cpu / wall, 2),
                         "cluster_startup_s": round(startup[workers], 2) if kind.startswith("dask") else None})
    finally:
        if not args.keep:
            import shutil

            shutil.rmtree(work, ignore_errors=True)
    return {
        "date_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "machine": {"cores": batch.default_workers(), "python": platform.python_version(),
                    "platform": platform.platform(), "markerfill": markerfill.__version__},
        "data": str(data),
        "copies": args.copies,
        "seed": args.seed,
        "blas_threads_local": args.blas_threads,
        "format": fmt,
        "rows": rows,
        "cpu_control": control,
    }


def markdown(doc: dict) -> str:
    lines = [
        f"Measured {doc['date_utc']} on {doc['machine']['cores']} cores ({doc['machine']['platform']}), "
        f"{doc['rows'][0]['trials']} trials ({doc['copies']} R-gapped copies of each shared trial, {doc['format']}), "
        f"`{doc['command']}`; BLAS threads per local worker: {doc['blas_threads_local'] or 'library default'}.",
        "",
        "| executor | workers | method | trials/min | median s | runs (s) | CPU s/trial | cores used | cluster start s |",
        "|---|---:|---|---:|---:|---|---:|---:|---:|",
    ]
    for r in doc["rows"]:
        start = "" if r["cluster_startup_s"] is None else f"{r['cluster_startup_s']:.2f}"
        lines.append(f"| {r['executor']} | {r['workers']} | {r['method']} | {r['trials_per_min']:.1f} | "
                     f"{r['median_s']:.2f} | {', '.join(f'{s:.2f}' for s in r['seconds'])} | "
                     f"{r['cpu_per_trial_s']:.2f} | {r['cores_used']:.2f} | {start} |")
    by = {(r["executor"], r["workers"], r["method"]): r for r in doc["rows"]}
    lines.append("")
    for (kind, w, m), r in by.items():
        if w == 2 and (kind, 1, m) in by:
            lines.append(f"- {kind}, {m}: 1 -> 2 workers = x{r['trials_per_min'] / by[(kind, 1, m)]['trials_per_min']:.2f}")
    ctl = doc.get("cpu_control")
    if ctl:
        lines.append(f"- CPU control ({ctl['tasks']} equal pure-Python tasks, no I/O): 1 worker "
                     f"{ctl['seconds'][1]:.2f} s, 2 workers {ctl['seconds'][2]:.2f} s = x{ctl['speedup']:.2f}")
    return "\n".join(lines)


def compare_trees(args) -> dict:
    """Run this script on each of ``args.trees`` (NAME=SRC) in turn, ``args.rounds`` times, on one
    folder of gappy trials; the runs' rows by tree."""
    import subprocess

    trees = dict(t.split("=", 1) for t in args.trees)
    work = Path(tempfile.mkdtemp(prefix="markerfill-batch-trees-"))
    try:
        gappy = work / "gappy"
        files = make_gappy_copies(Path(args.data), gappy, args.copies, args.seed, ".c3d")
        runs: dict[str, list[dict]] = {name: [] for name in trees}
        loads = []
        for rnd in range(args.rounds):
            for name, src in trees.items():
                out = work / f"{name}-{rnd}.json"
                cmd = [sys.executable, str(Path(__file__).resolve()), "--gappy", str(gappy), "--repeats", "1",
                       "--no-control", "--local-only", "--blas-threads", str(args.blas_threads or "none"),
                       "--json", str(out), "--methods", *(args.methods or ["lwpca"])]
                env = {**os.environ, "PYTHONPATH": os.path.abspath(src)}
                loads.append(os.getloadavg()[0])
                subprocess.run(cmd, env=env, check=True, capture_output=True)
                runs[name].append(json.loads(out.read_text()))
                rows = runs[name][-1]["rows"]
                print(f"round {rnd + 1} {name}: " + ", ".join(f"{r['workers']}w {r['method']} {r['trials_per_min']:.0f}/min"
                                                              for r in rows) + f" (load {loads[-1]:.1f})", file=sys.stderr)
    finally:
        if not args.keep:
            import shutil

            shutil.rmtree(work, ignore_errors=True)
    return {"date_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]), "trials": len(files),
            "copies": args.copies, "trees": trees, "load_average": [min(loads), max(loads)], "runs": runs}


def trees_markdown(doc: dict) -> str:
    """One row per tree, configuration and method: median trials/min, every run, CPU s per trial."""
    lines = [f"Measured {doc['date_utc']}, {doc['trials']} trials ({doc['copies']} R-gapped copies of each shared "
             f"trial, C3D), trees alternating {len(next(iter(doc['runs'].values())))} times, load average "
             f"{doc['load_average'][0]:.1f}-{doc['load_average'][1]:.1f} at the starts: `{doc['command']}`", "",
             "| tree | workers | method | trials/min (median) | runs | CPU s/trial (median) | cores used (median) |",
             "|---|---:|---|---:|---|---:|---:|"]
    for name, runs in doc["runs"].items():
        keys = dict.fromkeys((r["workers"], r["method"]) for run in runs for r in run["rows"])
        for workers, method in keys:
            rows = [r for run in runs for r in run["rows"] if (r["workers"], r["method"]) == (workers, method)]
            tpm = [r["trials_per_min"] for r in rows]
            lines.append(f"| {name} | {workers} | {method} | {statistics.median(tpm):.1f} | "
                         f"{', '.join(f'{x:.0f}' for x in tpm)} | {statistics.median(r['cpu_per_trial_s'] for r in rows):.3f} | "
                         f"{statistics.median(r['cores_used'] for r in rows):.2f} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default=str(data_dir()), help="shared trials folder (default: $MARKERFILL_DATA or ../shared/data)")
    p.add_argument("--methods", nargs="+", help="fill methods (default: pchip, plus lwpca and pca-r2 if registered)")
    p.add_argument("--copies", type=int, default=2, help="R-gapped copies of each shared trial (default 2)")
    p.add_argument("--repeats", type=int, default=3, help="runs per configuration; the median is reported (default 3)")
    p.add_argument("--blas-threads", type=lambda t: None if t.lower() == "none" else int(t), default=1,
                   help="BLAS threads per local worker (default 1; 'none' leaves the libraries' default)")
    p.add_argument("--local-only", action="store_true", help="skip the Dask LocalCluster runs")
    p.add_argument("--no-control", dest="control", action="store_false",
                   help="skip the CPU control (equal pure-Python tasks on 1 and 2 workers)")
    p.add_argument("--seed", type=int, default=0, help="base seed of the gaps (default 0)")
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    p.add_argument("--keep", action="store_true", help="keep the temporary folder of gappy trials and outputs")
    p.add_argument("--gappy", metavar="DIR", help="fill the gappy trials already in DIR instead of writing new ones")
    p.add_argument("--trees", metavar="NAME=SRC", nargs="+",
                   help="compare source trees: run this script on each in turn (see the module docstring)")
    p.add_argument("--rounds", type=int, default=4, help="with --trees: alternations of the trees (default 4)")
    args = p.parse_args()
    if args.trees:
        doc = compare_trees(args)
        if args.json:
            Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
        print(trees_markdown(doc))
        return
    doc = run(args)
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    print(markdown(doc))


if __name__ == "__main__":
    main()
