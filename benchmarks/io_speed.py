"""C3D reading and saving, in process: what a batch worker and ``markerfill fill`` spend around the fill.

For one C3D (default the shared ``cmu/135_02.c3d``): ``load``, then a copy with 8 gaps of 60
frames (seeded) filled by pchip, and the best of ``--repeats`` wall times (ms) of: ``load``,
``io.c3d.write`` (the patch of the point words), the read-back (``io._registry.readback_mismatch``),
``save`` of the filled trial (write, fsync, read-back, rename), ``save`` of the trial as read
(``unchanged=True`` where the tree has it: the byte copy).  The tree measured is the one
``markerfill`` imports from (``PYTHONPATH``); run it on two trees in turn to compare:

    PYTHONPATH=OLD/src python benchmarks/io_speed.py; PYTHONPATH=src python benchmarks/io_speed.py
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import markerfill
from markerfill.io import _registry, c3d

ROOT = Path(__file__).resolve().parents[1]


def best_ms(fn, repeats: int) -> float:
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
    return round(1e3 * min(walls), 2)


def main() -> None:
    data = Path(os.environ.get("MARKERFILL_DATA", ROOT.parent / "shared" / "data"))
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("path", nargs="?", default=str(data / "cmu" / "135_02.c3d"), help="a C3D file")
    p.add_argument("--repeats", type=int, default=15)
    args = p.parse_args()
    warnings.simplefilter("ignore")
    trial = markerfill.load(args.path)
    gappy = trial.copy()
    rng = np.random.default_rng(0)
    for _ in range(8):
        m, a = rng.integers(gappy.n_markers), rng.integers(0, gappy.n_frames - 100)
        gappy.positions[a:a + 60, m] = np.nan
    filled, _ = markerfill.fill(gappy, "pchip")
    unchanged = "unchanged" in inspect.signature(markerfill.save).parameters
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.c3d"
        times = {
            "load": best_ms(lambda: markerfill.load(args.path), args.repeats),
            "c3d.write": best_ms(lambda: c3d.write(filled, out), args.repeats),
            "read-back": best_ms(lambda: _registry.readback_mismatch(c3d, filled, out), args.repeats),
            "save filled": best_ms(lambda: markerfill.save(filled, out), args.repeats),
            "save as read": best_ms(lambda: markerfill.save(trial, out, **({"unchanged": True} if unchanged else {})),
                                    args.repeats),
        }
    print(json.dumps({"tree": str(Path(markerfill.__file__).parent), "file": args.path,
                      "frames": trial.n_frames, "markers": trial.n_markers, "ms": times}))


if __name__ == "__main__":
    main()
