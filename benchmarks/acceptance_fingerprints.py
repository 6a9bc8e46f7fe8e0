"""The acceptance step's helpers run on many trials, to compare two source trees bit for bit.

    PYTHONPATH=OLD/src python benchmarks/acceptance_fingerprints.py --save /tmp/old.pkl
    PYTHONPATH=src python benchmarks/acceptance_fingerprints.py --against /tmp/old.pkl

Trials: every C3D under $MARKERFILL_DATA (as read, and with 12 punched gaps of 5-300 frames),
every readable c3d-org file under $MARKERFILL_CONFORMANCE, and ``bench.speed.make_case``'s gaps
8 / 512, session 800, markers 200, frames 1000.  Per trial: ``observed_ranges`` (gap markers;
every marker where <= 60), ``GroundedRanges._of`` / ``of`` / ``reach`` per marker (25 at most),
``interpolation_error`` at six lengths, and on seeded fills of every gap (120 at most; exact to
300 mm off, some with a NaN sample) ``check_piece``, ``check_edge_steps``, ``check_grounded``
(both parts, both ends, a window's span), ``interpolate_piece`` and ``rigid_fill``.
``--against`` prints how many of the results differ in their bytes (0 = a pure reorganisation).
"""

from __future__ import annotations

import argparse
import glob
import os
import pickle
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _trials():
    import markerfill
    from markerfill.bench import speed
    from markerfill.synthetic import punch_gaps

    data = Path(os.environ.get("MARKERFILL_DATA", ROOT.parent / "shared" / "data"))
    conf = Path(os.environ.get("MARKERFILL_CONFORMANCE", ROOT.parent / "shared" / "conformance"))
    for p in sorted(glob.glob(str(data / "**" / "*.c3d"), recursive=True)):
        t = markerfill.load(p)
        yield Path(p).name, t
        yield Path(p).name + "+R", punch_gaps(t, 12, 5, 300, rng=3)[0]
    for p in sorted(glob.glob(str(conf / "c3d-org" / "*" / "*.c3d"))):
        try:
            t = markerfill.load(p)
        except Exception:  # noqa: BLE001 - the conformance suite's broken files
            continue
        if t.n_frames >= 3 and t.n_markers >= 2:
            yield "/".join(Path(p).parts[-2:]), t
    for sweep, n in (("gaps", 8), ("gaps", 512), ("session", 800), ("markers", 200), ("frames", 1000)):
        yield f"{sweep}:{n}", speed.make_case(sweep, n)[0]


def _results(t, rng) -> dict:
    from markerfill import acceptance as A
    from markerfill import constraints as C
    from markerfill.gaps import find_gaps

    tm = t.mm_view()
    pos = np.asarray(tm.positions, float)
    usable = tm.fillable
    gaps = [g for g in find_gaps(tm).gaps if usable[g.marker]]
    res = {}
    r = C.observed_ranges(pos, usable, markers=sorted({g.marker for g in gaps}))
    fields = ("lo", "hi", "max_step", "neighbours", "dist_lo", "dist_hi", "n_steps", "n_frames", "pooled_step",
              "largest_step")
    res["ranges"] = [getattr(r, f) for f in fields]
    if pos.shape[1] <= 60:
        res["ranges_all"] = [getattr(C.observed_ranges(pos), f) for f in fields]
    gr = C.GroundedRanges(pos, usable)
    mk = [int(m) for m in (range(pos.shape[1]) if pos.shape[1] <= 50 else rng.choice(pos.shape[1], 25, replace=False))]
    for m in mk:
        res[("of", m)] = gr._of(m)
        res[("ofn", m)] = gr.of(m, 30)
    lags = np.array([1, 2, 3, 7, 64, 100, 1000, 5000])
    for m in mk[:8]:
        res[("reach", m)] = gr.reach(m, lags)
        for o in mk[:6]:
            res[("reach", m, o)] = gr.reach(m, lags, o)
    for m in mk[:6]:
        for length in (1, 2, 5, 12, 30, 48):
            res[("interp", m, length)] = A.interpolation_error(pos, m, length)
    ctx = pos.copy()
    sel = gaps if len(gaps) <= 120 else [gaps[i] for i in rng.choice(len(gaps), 120, replace=False)]
    for i, g in enumerate(sel):  # seeded fills: a walk from an edge, exact to far off
        scale = (0.0, 5.0, 40.0, 300.0)[i % 4]
        a, b = g.first, g.last
        edges = [pos[e, g.marker] for e in (a - 1, b + 1) if 0 <= e < pos.shape[0] and np.isfinite(pos[e, g.marker]).all()]
        start = edges[0] if edges else np.zeros(3)
        fill = start + np.cumsum(rng.normal(0, scale / 10 + 0.1, size=(b - a + 1, 3)), axis=0)
        if i % 7 == 3:
            fill[rng.integers(0, b - a + 1)] = np.nan
        ctx[a: b + 1, g.marker] = fill
    for i, g in enumerate(sel):
        a, b, j = g.first, g.last, g.marker
        res[("piece", i)] = C.check_piece(ctx, j, a, b, r)
        res[("edge", i)] = C.check_edge_steps(ctx, gr.obs, j, a, b, r)
        for motion in (False, True):
            for at_end in (False, True):
                res[("grounded", i, motion, at_end)] = C.check_grounded(ctx, j, a, b, gr, at_end=at_end, motion=motion)
        res[("grounded-span", i)] = C.check_grounded(ctx, j, a, b, gr, motion=False, span=4 * (b - a + 1))
        res[("interp_piece", i)] = A.interpolate_piece(ctx, j, a, b)
        res[("rigid", i)] = A.rigid_fill(pos, ctx, j, a, b, usable=usable)
    return res


def _same(x, y) -> bool:
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        x, y = np.asarray(x), np.asarray(y)
        return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
    if isinstance(x, (list, tuple)):
        return type(x) is type(y) and len(x) == len(y) and all(_same(p, q) for p, q in zip(x, y))
    if isinstance(x, float) and isinstance(y, float):
        return np.float64(x).tobytes() == np.float64(y).tobytes()
    return type(x) is type(y) and x == y


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--save", metavar="PKL")
    ap.add_argument("--against", metavar="PKL")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    out = {}
    for name, t in _trials():
        try:
            out[name] = _results(t, np.random.default_rng(11))
        except Exception as e:  # noqa: BLE001 - recorded, compared like a result
            out[name] = repr(e)
    if args.save:
        with open(args.save, "wb") as fh:
            pickle.dump(out, fh)
    if args.against:
        with open(args.against, "rb") as fh:
            ref = pickle.load(fh)
        n = bad = 0
        for name in sorted(set(ref) | set(out)):
            a, b = ref.get(name), out.get(name)
            if not isinstance(a, dict) or not isinstance(b, dict):
                n += 1
                bad += a != b
                continue
            for k in sorted(set(a) | set(b), key=repr):
                n += 1
                if k not in a or k not in b or not _same(a[k], b[k]):
                    bad += 1
                    print("differs:", name, k)
        print(f"{len(out)} trials, {n} results, {bad} differ")
        return 1 if bad else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
