"""In-process timing of lwpca fills and of their acceptance step (issue 15), for one source tree.

    PYTHONPATH=OLD/src python benchmarks/accept_timing.py      # then the same with src; alternate them
    PYTHONPATH=src python benchmarks/accept_timing.py --rounds 3 --method lwpca

Cases: ``batch14`` (the 14 trials of ``batch_throughput.py``: 2 scenario-R copies of each
shared trial, filled one after the other), ``gaps:512`` and ``session:800``
(``markerfill.bench.speed.make_case``).  Per case, the best over ``--rounds`` of the total fill
time (s) and of the time spent in ``markerfill.acceptance.accept`` (s, wrapped where
``filling`` calls it), one BLAS thread, after a warm-up fill.  Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--method", default="lwpca")
    ap.add_argument("--cases", default="batch14,gaps:512,session:800")
    args = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    import markerfill
    from markerfill import filling
    from markerfill.bench import speed
    from batch_throughput import data_dir, make_gappy_copies

    warnings.simplefilter("ignore")
    spent = [0.0]
    real = filling.accept

    def timed(*a, **k):
        t0 = time.perf_counter()
        try:
            return real(*a, **k)
        finally:
            spent[0] += time.perf_counter() - t0

    filling.accept = timed
    cases = {}
    for name in args.cases.split(","):
        if name == "batch14":
            paths = make_gappy_copies(data_dir(), Path(tempfile.mkdtemp()), 2, 0, ".c3d")
            cases[name] = [markerfill.load(p) for p in paths]
        else:
            sweep, size = name.split(":")
            cases[name] = [speed.make_case(sweep, int(size))[0]]
    out = {}
    with threadpool_limits(1):
        markerfill.fill(speed.make_case("gaps", 8)[0], args.method)  # warm-up: lazy imports
        for name, trials in cases.items():
            best_fill = best_accept = float("inf")
            for _ in range(args.rounds):
                spent[0] = 0.0
                t0 = time.perf_counter()
                for t in trials:
                    markerfill.fill(t, args.method)
                best_fill = min(best_fill, time.perf_counter() - t0)
                best_accept = min(best_accept, spent[0])
            out[name] = {"fill_s": round(best_fill, 3), "accept_s": round(best_accept, 3)}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
