"""C3D reading and saving, in process: what a batch worker and ``markerfill fill`` spend around the fill.

For one C3D (default the shared ``cmu/135_02.c3d``): ``load``, then a copy with 8 gaps of 60
frames (seeded) filled by pchip, and the best of ``--repeats`` wall times (ms) of: ``load``,
``io.c3d.write`` (the patch of the point words), the read-back (``io._registry.readback_mismatch``),
``save`` of the filled trial (write, fsync, read-back, rename), ``save`` of the trial as read
(``unchanged=True`` where the tree has it: the byte copy).  The tree measured is the one
``markerfill`` imports from (``PYTHONPATH``); run it on two trees in turn to compare:

    PYTHONPATH=OLD/src python benchmarks/io_speed.py; PYTHONPATH=src python benchmarks/io_speed.py

``--batch DIR``: instead, what a batch worker spends on C3D per trial: ``batch.fill_one`` (load,
fill with ``--method``, save) on every trial under DIR, one BLAS thread, in process, with the CPU
time (``time.thread_time``, ms) of its ``load`` and ``save`` calls; the best of ``--repeats``
rounds per trial, averaged over the trials (e.g. the 14 R-gapped copies that
``benchmarks/batch_throughput.py`` makes: ``make_gappy_copies(data_dir(), DIR, 2, 0, ".c3d")``).
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import markerfill
from markerfill.io import _registry, c3d

ROOT = Path(__file__).resolve().parents[1]


def best_ms(fn, repeats: int) -> float:
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
    return round(1e3 * min(walls), 2)


def batch_ms(folder: Path, method: str, repeats: int) -> dict:
    """Mean over the trials of ``folder`` of the best CPU ms of load, save and the whole task."""
    import threadpoolctl

    import markerfill.io as io
    from markerfill import batch

    spent: dict[str, float] = {}

    def timed(name, fn):
        def wrapper(*args, **kwargs):
            start = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[name] = spent.get(name, 0.0) + time.thread_time() - start
        return wrapper

    io.load, io.save = timed("load", io.load), timed("save", io.save)  # what fill_one imports
    with tempfile.TemporaryDirectory() as out:
        plan = batch.plan_batch([folder], Path(out), method=method, force=True)
        jobs = list(getattr(plan, "jobs", plan))
        best: dict[str, dict[str, float]] = {}
        with threadpoolctl.threadpool_limits(1):
            for job in jobs:  # warm: imports, caches
                batch.fill_one(job)
            for _ in range(repeats):
                for job in jobs:
                    spent.clear()
                    result = batch.fill_one(job)
                    if result.status != "ok":
                        raise SystemExit(f"{job.input}: {result.reason}")
                    mine = best.setdefault(str(job.input), {})
                    for name, value in (("load", spent["load"]), ("save", spent["save"]),
                                        ("task", result.cpu_seconds)):
                        mine[name] = min(mine.get(name, np.inf), value)
    mean = {name: round(1e3 * float(np.mean([b[name] for b in best.values()])), 2) for name in ("load", "save", "task")}
    mean["load+save"] = round(mean["load"] + mean["save"], 2)
    return {"trials": len(best), "method": method, "cpu_ms_per_trial": mean}


def main() -> None:
    data = Path(os.environ.get("MARKERFILL_DATA", ROOT.parent / "shared" / "data"))
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("path", nargs="?", default=str(data / "cmu" / "135_02.c3d"), help="a C3D file")
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--batch", metavar="DIR", help="per-trial CPU of load and save in batch.fill_one on DIR's trials")
    p.add_argument("--method", default="lwpca", help="fill method of --batch (default lwpca)")
    args = p.parse_args()
    warnings.simplefilter("ignore")
    if args.batch:
        print(json.dumps({"tree": str(Path(markerfill.__file__).parent), "folder": args.batch,
                          **batch_ms(Path(args.batch), args.method, min(args.repeats, 5))}))
        return
    trial = markerfill.load(args.path)
    gappy = trial.copy()
    rng = np.random.default_rng(0)
    for _ in range(8):
        m, a = rng.integers(gappy.n_markers), rng.integers(0, gappy.n_frames - 100)
        gappy.positions[a:a + 60, m] = np.nan
    filled, _ = markerfill.fill(gappy, "pchip")
    unchanged = "unchanged" in inspect.signature(markerfill.save).parameters
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.c3d"
        times = {
            "load": best_ms(lambda: markerfill.load(args.path), args.repeats),
            "c3d.write": best_ms(lambda: c3d.write(filled, out), args.repeats),
            "read-back": best_ms(lambda: _registry.readback_mismatch(c3d, filled, out), args.repeats),
            "save filled": best_ms(lambda: markerfill.save(filled, out), args.repeats),
            "save as read": best_ms(lambda: markerfill.save(trial, out, **({"unchanged": True} if unchanged else {})),
                                    args.repeats),
        }
    print(json.dumps({"tree": str(Path(markerfill.__file__).parent), "file": args.path,
                      "frames": trial.n_frames, "markers": trial.n_markers, "ms": times}))


if __name__ == "__main__":
    main()
