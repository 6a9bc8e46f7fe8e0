"""Issue 3's speed figures: one M9 window, and a 5 000-frame trial with 8 gaps, filled by lwpca.

Usage, from the project root::

    python benchmarks/speed_targets.py [--trials N] [--seed S] [--method NAME]

Times ``markerfill.fill`` (the method's own time, ``FillReport.seconds``) in this process with
one BLAS thread, on real data through the benchmark protocol:

- M9 ``within``: the protocol's trials (400-frame test window, 9 markers missing for 370
  frames, K = 4 training windows of 400 frames) of every CMU and HDM05 trial long enough for
  ``within``; median and quartiles per file and over all;
- R-like: the first 5 000 frames of each CMU/HDM05 trial that long, 8 gaps of 10-600 frames
  (``synthetic.punch_gaps``, seeded), the trial itself as the only training data.

Prints a Markdown table.  The reference code's figure to compare with (issue 3): 1.86 s
median per M9 trial on this machine.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import markerfill
from markerfill.bench import protocol
from markerfill.bench.runner import default_data_dir, load_truth
from markerfill.synthetic import punch_gaps

WITHIN = ["cmu/135_02.c3d", "cmu/85_12.c3d", "hdm05/HDM_bd_05-01_01_120.c3d", "hdm05/HDM_mm_01-02_03_120.c3d"]
REFERENCE_M9_S = 1.86


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=25, help="M9 trials per file (and R draws per file / 5)")
    ap.add_argument("--seed", type=int, default=0, help="base seed of the protocol's trials")
    ap.add_argument("--method", default="lwpca")
    args = ap.parse_args(argv)
    data = default_data_dir()
    missing = [f for f in WITHIN if not (data / f).is_file()]
    if missing:
        print(f"speed_targets: {data}: missing {', '.join(missing)} (set MARKERFILL_DATA)", file=sys.stderr)
        return 2
    truths = {f: load_truth(data / f) for f in WITHIN}
    lines = [f"`python benchmarks/speed_targets.py --trials {args.trials} --seed {args.seed} --method {args.method}`",
             "", "| case | file | fills | median ms | quartiles ms |", "|---|---|---:|---:|---|"]
    everything = []
    with threadpool_limits(limits=1, user_api="blas"):
        markerfill.fill(truths[WITHIN[0]], args.method)  # imports and caches outside the timing
        for f, truth in truths.items():
            times = []
            for i in range(args.trials):
                seed = protocol.trial_seed(args.seed, f, "M9", "within", i)
                case = protocol.make_case(truth, f, "M9", "within", i, seed)
                _, rep = markerfill.fill(case.gappy, args.method, train=case.training)
                times.append(rep.seconds)
            everything += times
            q = np.percentile(times, [25, 50, 75]) * 1e3
            lines.append(f"| M9 within | {Path(f).stem} | {len(times)} | {q[1]:.1f} | {q[0]:.1f}–{q[2]:.1f} |")
        q = np.percentile(everything, [25, 50, 75]) * 1e3
        lines.append(f"| M9 within | all | {len(everything)} | **{q[1]:.1f}** | {q[0]:.1f}–{q[2]:.1f} |")
        r_times = []
        for f, truth in truths.items():
            if truth.n_frames < 5000:
                continue
            whole = truth.select_frames(0, 5000)
            for i in range(max(1, args.trials // 5)):
                gappy, _ = punch_gaps(whole, 8, 10, 600, rng=1000 + i)
                _, rep = markerfill.fill(gappy, args.method)
                r_times.append(rep.seconds)
        q = np.percentile(r_times, [25, 50, 75]) * 1e3
        lines.append(f"| 5 000 frames, 8 gaps of 10–600, self | CMU+HDM05 | {len(r_times)} | **{q[1]:.0f}** | "
                     f"{q[0]:.0f}–{q[2]:.0f} |")
    med = float(np.median(everything))
    lines += ["", f"M9 median {med * 1e3:.1f} ms: {REFERENCE_M9_S / med:.0f}× faster than the reference code's "
              f"{REFERENCE_M9_S} s (issue 3, same machine); target < 50 ms: {'met' if med < 0.05 else 'missed'}."]
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
