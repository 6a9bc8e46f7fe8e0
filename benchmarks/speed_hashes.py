"""Fingerprints of fills, to prove that a reorganisation is pure: sha256 of the filled positions
(and of the confidence, where the method estimates one) per (trial, method).

    python benchmarks/speed_hashes.py > before.txt      # on the old tree
    python benchmarks/speed_hashes.py > after.txt       # on the new tree
    diff before.txt after.txt                           # empty = fills hash-identical

Trials: real ones where $MARKERFILL_DATA / $MARKERFILL_CONFORMANCE have them (cmu/135_02 with
8 scenario-R-like gaps, gait/Eb015pr and c3d-org sample09/PlugInC3D with their own gaps) and
synthetic ones (a 26-marker 3 000-frame session with 200 gaps; 82 markers, 8 gaps; with ``--heavy``
also ``bench.speed``'s 512-gap 20 000-frame trial and 800-gap session; ``--files`` adds trial
files with their own gaps).  ``--save``
keeps the fills, and ``--against`` that file prints the largest difference (mm) from them.
``--outcomes F.json`` also writes every gap's outcome (status, samples filled, each piece's
rows, the model that filled it and why) and each report's notes, so that the acceptance step's
results of two trees can be compared too (``cmp before.json after.json``).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def trials(heavy: bool = False, files=()):
    import markerfill
    from markerfill.bench import speed
    from markerfill.synthetic import punch_gaps

    data = Path(os.environ.get("MARKERFILL_DATA", ROOT.parent / "shared" / "data"))
    conf = Path(os.environ.get("MARKERFILL_CONFORMANCE", ROOT.parent / "shared" / "conformance"))
    out = []
    if (data / "cmu/135_02.c3d").is_file():
        t = markerfill.load(data / "cmu/135_02.c3d")
        out.append(("135_02+8gaps", punch_gaps(t, 8, 10, 600, rng=7)[0]))
    for name, path in (("Eb015pr", data / "gait/Eb015pr.c3d"), ("PlugInC3D", conf / "c3d-org/sample09/PlugInC3D.c3d")):
        if path.is_file():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                out.append((name, markerfill.load(path)))
    session = speed._bodies(26, 3000, 5)
    out.append(("synthetic-session", punch_gaps(session, 200, 10, 240, rng=5)[0]))
    out.append(("synthetic-82", speed.make_case("markers", 82)[0]))
    if heavy:
        out.append(("gaps-512", speed.make_case("gaps", 512)[0]))
        out.append(("session-800", speed.make_case("session", 800)[0]))
    for path in files:  # (with their own gaps)
        out.append((Path(path).name, speed.make_case("file", str(path))[0]))
    return out


def fills(methods, heavy: bool = False, files=()):
    import markerfill

    for name, trial in trials(heavy, files):
        for m in methods:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                filled, rep = markerfill.fill(trial, m)
            yield name, m, filled, rep


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--methods", default="lwpca,pchip,pca-r2")
    ap.add_argument("--save", metavar="NPZ", help="also save the filled positions (to diff two trees)")
    ap.add_argument("--heavy", action="store_true", help="also the 512-gap trial and the 800-gap session (slow)")
    ap.add_argument("--against", metavar="NPZ", help="print the largest difference (mm) from a --save file")
    ap.add_argument("--outcomes", metavar="JSON", help="also write every gap's outcome and the notes (to diff two trees)")
    ap.add_argument("--files", nargs="*", default=[], metavar="PATH", help="also these trial files, with their own gaps")
    args = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    saved = {}
    ref = np.load(args.against) if args.against else None
    with threadpool_limits(1):  # BLAS threads change the rounding: one, as every command uses
        results = list(fills(args.methods.split(","), args.heavy, args.files))
    for name, m, filled, rep in results:
        pos = np.ascontiguousarray(filled.positions)
        h = hashlib.sha256(pos.tobytes()).hexdigest()[:16]
        conf = rep.confidence
        hc = "-" if conf is None else hashlib.sha256(np.ascontiguousarray(conf).tobytes()).hexdigest()[:16]
        line = f"{name:20s} {m:8s} positions {h} confidence {hc} filled {rep.frames_filled}"
        if ref is not None:
            other = ref[f"{name}|{m}"]
            both = np.isfinite(other) & np.isfinite(pos)
            diff = float(np.abs(other - pos)[both].max(initial=0.0))
            line += f" max|diff| {diff:.3g} (NaN where other is not: {int((np.isnan(pos) != np.isnan(other)).sum())})"
        print(line, flush=True)
        saved[f"{name}|{m}"] = pos
    if args.save:
        np.savez_compressed(args.save, **saved)
    if args.outcomes:
        import json

        with open(args.outcomes, "w") as fh:
            json.dump([{"trial": name, "method": m, "notes": rep.notes,
                        "gaps": [[o.gap.marker, o.gap.first, o.gap.last, o.status, o.filled,
                                  [[p.first, p.last, p.model, p.reason] for p in (o.pieces or [])]]
                                 for o in rep.outcomes]}
                       for name, m, _, rep in results], fh, indent=0, default=str)
    return 0


if __name__ == "__main__":
    sys.exit(main())
