"""lwpca's marginal cost per gap against the linear-algebra floor, source trees taking turns.

Each round runs ``markerfill.bench.speed.floor([8, 512])`` once per tree, each in a fresh
process (one BLAS thread): the 8- and 512-gap fills (best of 3) and the floor of the maps the
512-gap fill built.  Per gap = (t512 - t8) / 504, the floor likewise.  The floor is itself a
timing and moves with the machine's load, so one run's ratio can be off by 10-30 %; this prints
every round and the medians.

    python benchmarks/floor_rounds.py --rounds 4 before=/path/to/old/src after=src
"""

from __future__ import annotations

import argparse
import statistics

from speed_compare import FLOOR, _run  # (the same snippet and subprocess as speed_compare --floor)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("trees", nargs="+", metavar="NAME=SRC")
    ap.add_argument("--rounds", type=int, default=4)
    args = ap.parse_args()
    trees = [t.split("=", 1) for t in args.trees]
    results: dict[str, list[tuple[float, float, float, float]]] = {name: [] for name, _ in trees}
    for r in range(args.rounds):
        for name, src in trees:
            a, b = _run(src, FLOOR, "8,512", 3)
            span = b["gaps"] - a["gaps"]
            per = (b["seconds"] - a["seconds"]) / span * 1e3
            floor = (b["floor_s"] - a["floor_s"]) / span * 1e3
            results[name].append((b["seconds"], per, floor, per / floor))
            print(f"{name} round {r}: 512 gaps {b['seconds']:.3f} s, per gap {per:.2f} ms, "
                  f"floor {floor:.2f} ms, ratio {per / floor:.2f}", flush=True)
    for name, rows in results.items():
        med = [statistics.median(x[i] for x in rows) for i in range(4)]
        print(f"{name}: medians: 512 gaps {med[0]:.3f} s, per gap {med[1]:.2f} ms, floor {med[2]:.2f} ms, "
              f"ratio {med[3]:.2f} (range {min(x[3] for x in rows):.2f}-{max(x[3] for x in rows):.2f})")


if __name__ == "__main__":
    main()
