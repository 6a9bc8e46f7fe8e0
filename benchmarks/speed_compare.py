"""Before/after speed figures along issue 15's axes, interleaved between source trees.

Each point (sweep, size, method) is measured in a fresh process per tree, the trees taking
turns ``--rounds`` times (so that load changes on a shared machine spread over all of them);
the figure per tree is the best (min) over rounds of the best of ``--inner`` fills, each
process warmed up by one small fill first (imports are start-up, measured by ``--startup``).  Peak
memory (tracemalloc, whole ``markerfill.fill`` call) is taken once per tree.

    python benchmarks/speed_compare.py --tree before=/tmp/base/src --tree after=src \\
        --points gaps:8,512 frames:1000,100000 --methods lwpca,pchip,pca-r2 --json out.json

A tree is any folder holding the ``markerfill`` package whose ``bench/speed.py`` has
``make_case`` (copy this tree's file into an older checkout to measure it).  The sweep
``file:PATH1,PATH2`` measures trials read from files, with their own gaps (the peak after one
warm fill of the same trial, so lazy imports are not counted).  ``--startup``
adds the wall time of ``python -m markerfill fill`` on a trial with no gap, and ``--floor``
the lwpca linear-algebra floor of the gaps sweep (:func:`markerfill.bench.speed.floor`).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np

POINT = r"""
import json, sys, warnings, tracemalloc
from threadpoolctl import threadpool_limits
from markerfill.bench import speed
sweep, size, method, inner, mem = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5] == "1"
size = size if sweep == "file" else int(size)
with threadpool_limits(1):
    speed._one(method, speed.make_case("frames", 1000)[0], 1)  # warm-up: lazy imports outside the timing
    gappy, mask = speed.make_case(sweep, size)
    sec = speed._one(method, gappy, inner)
    peak = speed._peak_mib(method, gappy) if mem else float("nan")
print(json.dumps({"seconds": sec, "peak_mib": peak, "ratio": peak * 2**20 / gappy.positions.nbytes}))
"""

FLOOR = r"""
import json, sys
from threadpoolctl import threadpool_limits
from markerfill.bench import speed
with threadpool_limits(1):
    print(json.dumps(speed.floor([int(x) for x in sys.argv[1].split(",")], repeats=int(sys.argv[2]))))
"""

START = r"""
import json, sys
from markerfill.bench import speed
print(json.dumps(speed.startup(repeats=int(sys.argv[1]), path=sys.argv[2] or None)))
"""


def _run(tree: str, code: str, *args) -> dict:
    env = dict(os.environ, PYTHONPATH=tree, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    res = subprocess.run([sys.executable, "-c", code, *map(str, args)], env=env, capture_output=True, text=True)
    if res.returncode:
        raise RuntimeError(f"{tree}: {res.stderr.strip().splitlines()[-1] if res.stderr.strip() else res.returncode}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def markdown(paths: list[str]) -> str:
    """Tables of saved ``--json`` results: per sweep, seconds per tree, after/before, peak ratio,
    and the growth exponent per tree and method."""
    from markerfill.bench.speed import exponent

    points, extra = [], {}
    for path in paths:
        with open(path) as fh:
            got = json.load(fh)
        points += got.get("points", [])
        extra.update({k: v for k, v in got.items() if k != "points"})
    out = []
    names = [k for k in ("before", "after") if any(k in p for p in points)]
    for sweep in dict.fromkeys(p["sweep"] for p in points):
        rows = [p for p in points if p["sweep"] == sweep]
        out += [f"### {sweep}", "", "| size | method | " + " | ".join(f"{n} s" for n in names)
                + " | after/before | " + " | ".join(f"{n} peak ×" for n in names) + " |",
                "|---:|---|" + "---:|" * (2 * len(names) + 1)]
        for p in rows:
            ratio = p["after"] / p["before"] if "after" in p and "before" in p else float("nan")
            out.append(f"| {p['size']} | {p['method']} | " + " | ".join(f"{p[n]:.3f}" if n in p else "–" for n in names)
                       + f" | {ratio:.2f} | " + " | ".join(f"{p[n + '_peak_ratio']:.1f}" if n + "_peak_ratio" in p else "–"
                                                          for n in names) + " |")
        if sweep != "file" and len({p["size"] for p in rows}) > 1:
            for m in dict.fromkeys(p["method"] for p in rows):
                mine = sorted((p for p in rows if p["method"] == m), key=lambda p: p["size"])
                exps = [f"{n} {exponent([p['size'] for p in mine if n in p], [p[n] for p in mine if n in p]):.2f}"
                        for n in names if any(n in p for p in mine)]
                out.append(f"| exponent | {m} | " + ", ".join(exps) + " |" + " |" * (2 * len(names)))
        out.append("")
    return "\n".join(out) + ("\n" + json.dumps(extra, indent=1) if extra else "")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--report", nargs="+", metavar="JSON", help="print saved results as Markdown and exit")
    ap.add_argument("--tree", action="append", default=[], metavar="NAME=SRC", help="a source tree (repeatable)")
    ap.add_argument("--points", nargs="*", default=[], metavar="SWEEP:S1,S2")
    ap.add_argument("--methods", default="lwpca,pchip,pca-r2")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--inner", type=int, default=2)
    ap.add_argument("--memory", action="store_true", help="also trace peak memory (once per tree)")
    ap.add_argument("--floor", metavar="N1,N2", help="lwpca floor at these gap counts")
    ap.add_argument("--startup", action="store_true")
    ap.add_argument("--startup-file", default="", help="trial with no gap for --startup (default synthetic)")
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args(argv)
    if args.report:
        print(markdown(args.report))
        return 0
    trees = dict(t.split("=", 1) for t in args.tree)
    methods = args.methods.split(",")
    results: list[dict] = []
    for spec in args.points:
        sweep, sizes = spec.split(":")
        for size in (sizes.split(",") if sweep == "file" else map(int, sizes.split(","))):
            for m in methods:
                row = {"sweep": sweep, "size": size, "method": m}
                for r in range(args.rounds):
                    for name, tree in trees.items():
                        got = _run(tree, POINT, sweep, size, m, args.inner, int(args.memory and r == 0))
                        row[name] = min(row.get(name, np.inf), got["seconds"])
                        if args.memory and r == 0:
                            row[f"{name}_peak_ratio"] = got["ratio"]
                results.append(row)
                print(json.dumps(row), flush=True)
    extra: dict = {}
    if args.floor:
        extra["floor"] = {name: _run(tree, FLOOR, args.floor, 3) for name, tree in trees.items()}
        print(json.dumps(extra["floor"]), flush=True)
    if args.startup:
        st: dict = {}
        for _ in range(args.rounds):
            for name, tree in trees.items():
                got = _run(tree, START, 3, args.startup_file)
                if name not in st or got["wall_s"] < st[name]["wall_s"]:
                    st[name] = got
        extra["startup"] = st
        print(json.dumps(st), flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"points": results, **extra}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
