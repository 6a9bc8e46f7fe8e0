"""Do the true values of one-sided gap pieces pass the extrapolation check? (docs/plausibility.md 2.1)

Cases: the T masks of the shared real-gap trials (the trial's own missing mask rolled by an
offset in [F/4, 3F/4], 5 offsets each) and edge gaps punched into the clean trials under
MARKERFILL_DATA (8 markers, 0.3-3 s, at the start or the end, 6 draws each).  For every piece
of a gap touching the trial's start or end whose true values are all known,
``constraints.check_grounded`` is run on the true values written into the punched samples.
Prints the running count and the failures.

Usage, from the project root::

    python benchmarks/grounded_truth.py [--factor 1.5]
"""
import argparse
import markerfill.constraints as _c
_ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
_ap.add_argument("--factor", type=float, default=_c.REACH_FACTOR, help="REACH_FACTOR to try (default: the module's)")
_ap.add_argument("--min-common", type=int, default=_c.GROUNDED_MIN_COMMON,
                 help="GROUNDED_MIN_COMMON to try (default: the module's)")
_ap.add_argument("--inside", action="store_true",
                 help="also check pieces of gaps inside the trial (both sides observed)")
_args = _ap.parse_args()
_c.REACH_FACTOR = _args.factor
_c.GROUNDED_MIN_COMMON = _args.min_common

import numpy as np, markerfill as mf
from markerfill.constraints import GroundedRanges, check_grounded, split_gap, unobserved_edge
from markerfill.bench import real_gap_files
from markerfill.gaps import find_gaps
from pathlib import Path
from markerfill.bench.runner import default_data_dir
real, _ = real_gap_files()
clean = [p for p in sorted(default_data_dir().rglob("*.c3d")) if "Eb015pr" not in p.name]
tot = fail = 0; fails = []
def check(truth, gappy, usable, tag):
    global tot, fail
    n = truth.shape[0]
    miss = np.isnan(gappy).any(axis=2) & usable[None]
    g = GroundedRanges(gappy, usable)
    seen_any = ~miss & usable[None]
    punched = miss & ~np.isnan(truth).any(axis=2)
    for j in np.flatnonzero(usable):
        m = miss[:, j]
        if not m.any(): continue
        # runs
        d = np.diff(np.r_[0, m.astype(int), 0]); st = np.flatnonzero(d == 1); en = np.flatnonzero(d == -1) - 1
        for a0, b0 in zip(st, en):
            if not (a0 == 0 or b0 == n - 1 or _args.inside): continue
            at_end = a0 > 0
            cut = unobserved_edge(seen_any, a0, b0)
            if cut is not None:
                if cut[1] == b0: b0 = cut[0] - 1
                else: a0 = cut[1] + 1
            if a0 > b0: continue
            for a, b in split_gap(miss, j, a0, b0, 30):
                if not punched[a:b+1, j].all(): continue  # truth known over the whole piece
                ctx = np.where(np.isnan(gappy), truth, gappy)
                tot += 1
                why = check_grounded(ctx, j, a, b, g, at_end=at_end, motion=(a0 == 0 or b0 == n - 1))
                if why:
                    fail += 1; fails.append((tag, j, a, b, why))
for p in real:
    t = mf.load(p).mm_view(); pos = t.positions; usable = t.fillable
    obs = ~np.isnan(pos).any(axis=2)
    rng = np.random.default_rng(0)
    for k in range(5):
        off = int(rng.integers(pos.shape[0] // 4, 3 * pos.shape[0] // 4 + 1))
        mask = np.roll(~obs & usable[None], off, axis=0) & obs
        gappy = pos.copy(); gappy[mask] = np.nan
        check(pos, gappy, usable, f"{p.name} T{k}")
    print(p.name, tot, fail, flush=True)
for p in clean:
    t = mf.load(p).mm_view(); pos = t.positions; usable = t.fillable
    n = pos.shape[0]
    rng = np.random.default_rng(1)
    for k in range(6):
        gappy = pos.copy()
        for j in rng.choice(np.flatnonzero(usable), size=min(8, usable.sum()), replace=False):
            L = int(rng.integers(int(0.3 * t.rate), int(3 * t.rate)))
            if rng.random() < 0.5: gappy[:L, j] = np.nan
            else: gappy[n - L:, j] = np.nan
        check(pos, gappy, usable, f"{p.name} E{k}")
    print(p.name, tot, fail, flush=True)
print("pieces", tot, "fail", fail)
for f in fails[:40]: print(f)
