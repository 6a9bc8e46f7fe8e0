"""Scenario T like for like: each method's error on the samples the default method fills.

The bench scores each method on the samples *it* fills, so a method that leaves its worst
pieces looks better than one that fills everything.  This script fills scenario T's cases
(PROTOCOL.md v2, the same seeds as ``markerfill bench --real-gaps``) with the default method
and the others, and prints, per trial with real gaps: the default's mean e3d (mm) on what it
fills, every other method's mean e3d on those same samples (where it leaves some of them: the
share it fills, and the default's own error on that share), and PCHIP's mean e3d on the
samples the default leaves (what leaving them avoided).

Usage, from the project root::

    python benchmarks/t_same_samples.py [--trials 10] [--methods default,lwpca,pchip,pca-r2]
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

import markerfill
from markerfill.bench import protocol, real_gap_files
from markerfill.bench.runner import load_truth


def _key(path) -> str:
    text = str(path)
    return "conformance/" + text.split("conformance/")[-1] if "conformance/" in text else "gait/" + path.name


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--methods", default="default,lwpca,pchip,pca-r2",
                    help="the first is the reference (\"default\": what fill does with no method named)")
    args = ap.parse_args()
    methods = args.methods.split(",")
    warnings.simplefilter("ignore")
    files, _ = real_gap_files()
    print(f"| trial | {methods[0]} e3d (share of the punched samples it fills) | "
          + " | ".join(f"{m} on the same samples" for m in methods[1:]) + " | pchip where it leaves |")
    print("|---|---:|" + "---:|" * (len(methods) - 1) + "---:|")
    for path in files:
        key = _key(path)
        truth = load_truth(path)
        sums = {m: [0.0, 0] for m in methods}
        mine = {m: [0.0, 0] for m in methods}
        left = [0.0, 0]
        total = 0
        for i in range(args.trials):
            case = protocol.make_case(truth, key, "T", "self", i, protocol.trial_seed(0, key, "T", "self", i))
            err = {}
            for m in dict.fromkeys(methods + ["pchip"]):
                out, _ = markerfill.fill(case.gappy, m)
                err[m] = np.linalg.norm(out.in_mm().positions - case.truth, axis=2)[case.mask]
            ref = np.isfinite(err[methods[0]])
            total += ref.size
            for m in methods:
                both = ref & np.isfinite(err[m])
                sums[m][0] += float(err[m][both].sum())
                sums[m][1] += int(both.sum())
                mine[m][0] += float(err[methods[0]][both].sum())  # the reference on those same samples
                mine[m][1] += int(both.sum())
            gone = ~ref & np.isfinite(err["pchip"])
            left[0] += float(err["pchip"][gone].sum())
            left[1] += int(gone.sum())

        def mean(s):
            return f"{s[0] / s[1]:.1f}" if s[1] else "n/a"

        share = sums[methods[0]][1] / total * 100 if total else 0.0
        others = " | ".join(mean(sums[m]) + ("" if sums[m][1] == sums[methods[0]][1] else
                                             f" ({sums[m][1] / max(sums[methods[0]][1], 1) * 100:.0f} %, "
                                             f"{methods[0]} {mean(mine[m])} there)")
                            for m in methods[1:])
        print(f"| {path.name} | {mean(sums[methods[0]])} ({share:.0f} %) | {others} | {mean(left)} |", flush=True)


if __name__ == "__main__":
    main()
