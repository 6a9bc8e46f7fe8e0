"""Issue 10's plausibility target on the shared trials with real gaps: filled samples outside the
observed volume (+10 % of its range) and touched by a step above 3x the marker's largest observed
step, per method, with the acceptance step's checks on and off.

Usage, from the project root::

    python benchmarks/plausibility_real.py [--methods lwpca,pchip] [FILES...]

Default files: gait/Eb015pr.c3d (MARKERFILL_DATA) and, under MARKERFILL_CONFORMANCE (default
../shared/conformance), c3d-org sample09/PlugInC3D.c3d, sample04/sub_labels.c3d,
sample02/pc_real.c3d.  Points that are model outputs (labels with Angles, Force, Moment, Power,
Reaction: PlugInGait's outputs, which these files store as points) are dropped before the fill
(they are carried, never filled, once the C3D reader marks them).  One BLAS thread.  Prints a
Markdown table.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import markerfill
from markerfill.bench.runner import default_data_dir
from markerfill.constraints import plausibility_counts
from markerfill.trial import Trial

OUTPUTS = re.compile(r"Angles|Force|Moment|Power|Reaction", re.I)


def default_files() -> list[Path]:
    conf = Path(os.environ.get("MARKERFILL_CONFORMANCE", default_data_dir().parent / "conformance")) / "c3d-org"
    return [default_data_dir() / "gait/Eb015pr.c3d", conf / "sample09/PlugInC3D.c3d",
            conf / "sample04/sub_labels.c3d", conf / "sample02/pc_real.c3d"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="*", type=Path)
    ap.add_argument("--methods", default="lwpca,pchip")
    args = ap.parse_args(argv)
    files = [f for f in (args.files or default_files()) if f.is_file()]
    print("| trial | missing | method | checks | filled | outside | jumps | bad % | left pieces | fallback pieces | s |")
    print("|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|")
    with threadpool_limits(limits=1, user_api="blas"):
        for f in files:
            full = markerfill.load(f)
            keep = np.array([not OUTPUTS.search(n) for n in full.labels]) & full.fillable
            trial = Trial(full.positions[:, keep], [full.labels[i] for i in np.flatnonzero(keep)], full.rate,
                          full.unit, full.first_frame, source=full.source)
            keep = np.ones(trial.n_markers, bool)
            miss = trial.missing.mean()
            for method in args.methods.split(","):
                for checks in (False, True):
                    t0 = time.perf_counter()
                    out, rep = markerfill.fill(trial, method, checks=checks)
                    dt = time.perf_counter() - t0
                    c = plausibility_counts(trial.in_mm().positions[:, keep], out.in_mm().positions[:, keep])
                    pieces = [p for o in rep.outcomes if keep[o.gap.marker] for p in o.pieces]
                    left = sum(p.model is None and p.reason != "the method could not fill it" for p in pieces)
                    fb = sum(p.model is not None and bool(p.reason) for p in pieces)  # replaced or re-solved: a reason
                    print(f"| {f.name} | {miss:.0%} | {method} | {'on' if checks else 'off'} | {c['filled']} | "
                          f"{c['outside']} | {c['jumps']} | {100 * c['bad_fraction']:.2f} | {left} | {fb} | {dt:.1f} |",
                          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
