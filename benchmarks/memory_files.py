"""Peak memory of whole fills on every C3D file of the conformance suite, per method.

For each file that loads and has gaps: one warm fill, then the traced peak of a second
(``markerfill.bench.speed._peak_mib``, as ``tests/test_memory.py`` measures), as a ratio to the
positions array's bytes (issue 15's target: at most 3x for lwpca, pchip and pca-r2).  Each file
runs in a fresh process (lazy imports and caches of one file do not count for the next).

    python benchmarks/memory_files.py                      # $MARKERFILL_CONFORMANCE/c3d-org
    python benchmarks/memory_files.py --methods lwpca --tree /path/to/old/src
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ONE = r"""
import json, sys, warnings
warnings.simplefilter("ignore")
import numpy as np
from threadpoolctl import threadpool_limits
import markerfill
from markerfill.bench import speed
path, methods = sys.argv[1], sys.argv[2].split(",")
try:
    trial = markerfill.load(path)
except Exception as exc:  # (a file the readers refuse: said, not measured)
    print(json.dumps({"error": str(exc).splitlines()[0][:100]})); sys.exit()
row = {"shape": list(trial.positions.shape[:2]), "missing": float(np.isnan(trial.positions).any(axis=2).mean())}
with threadpool_limits(1):
    for m in methods:
        if row["missing"] == 0:
            break
        markerfill.fill(trial, m)  # (warm: imports and first-use caches outside the peak)
        row[m] = speed._peak_mib(m, trial) * 2**20 / trial.positions.nbytes
print(json.dumps(row))
"""


def main() -> None:
    from markerfill.bench.runner import default_conformance_dir

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--folder", type=Path, default=None, help="default: $MARKERFILL_CONFORMANCE/c3d-org")
    ap.add_argument("--methods", default="lwpca,pchip,pca-r2")
    ap.add_argument("--tree", default=None, help="a source folder holding the markerfill package to measure instead")
    args = ap.parse_args()
    folder = args.folder or default_conformance_dir() / "c3d-org"
    files = sorted(p for p in folder.rglob("*") if p.suffix.lower() == ".c3d")
    if not files:
        sys.exit(f"memory_files: no C3D file under {folder} (set MARKERFILL_CONFORMANCE)")
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    if args.tree:
        env["PYTHONPATH"] = args.tree
    methods = args.methods.split(",")
    worst = {m: (0.0, "") for m in methods}
    print(f"| file | frames x markers | missing | {' | '.join(methods)} |")
    print("|---|---|---:|" + "---:|" * len(methods))
    for path in files:
        out = subprocess.run([sys.executable, "-P", "-c", ONE, str(path), args.methods], env=env,
                             capture_output=True, text=True, check=True).stdout
        row = json.loads(out.strip().splitlines()[-1])
        name = path.relative_to(folder).as_posix()
        if "error" in row:
            print(f"| {name} | not read: {row['error']} | | {' | '.join('' for _ in methods)} |")
            continue
        cells = [f"{row[m]:.2f}x" if m in row else "no gap" for m in methods]
        for m in methods:
            if m in row and row[m] > worst[m][0]:
                worst[m] = (row[m], name)
        print(f"| {name} | {row['shape'][0]} x {row['shape'][1]} | {100 * row['missing']:.0f} % | {' | '.join(cells)} |")
    print()
    print("worst: " + "; ".join(f"{m} {v:.2f}x ({f})" for m, (v, f) in worst.items()))


if __name__ == "__main__":
    main()
