"""The C3D writer of two source trees on the same changes: output bytes, warnings and read-back verdicts.

For every C3D under $MARKERFILL_DATA and $MARKERFILL_CONFORMANCE (defaults ../shared/data,
../shared/conformance), read it and write 8 kinds of change through ``io.c3d.write``: none;
missing samples filled; observed samples moved, made missing and residuals changed; values beyond
the file's range and exact zeros; fills and changes together; fills read with
``zero_is_missing=False``; every label renamed (the ezc3d rebuild); no original bytes (a fresh
file).  Each tree runs in its own process (``PYTHONPATH``); a case differs when the bytes
written, the warnings or ``readback_mismatch``'s verdict differ.

    python benchmarks/c3d_write_compare.py OLD/src src
"""

from __future__ import annotations

import glob
import os
import pickle
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CASES = r'''
import sys, pickle, warnings, hashlib, tempfile, os
from pathlib import Path
import numpy as np
from markerfill.io import c3d, _registry
out = {}
d = tempfile.mkdtemp()
for f in sys.argv[1:]:
    for variant in range(8):
        try:
            with warnings.catch_warnings(record=True) as w:
                warnings.simplefilter("always")
                t = c3d.read(f, zero_is_missing=variant != 5)
                rng = np.random.default_rng(variant)
                g = t.copy()
                miss = g.missing
                if variant in (1, 4, 5):  # fill missing samples
                    idx = np.argwhere(miss)[:500]
                    g.positions[idx[:, 0], idx[:, 1]] = rng.normal(0, 500 * (1 if g.unit == "mm" else 0.001), (len(idx), 3))
                    if g.residuals is not None:
                        g.residuals[idx[:, 0], idx[:, 1]] = 0.0
                if variant in (2, 4):  # move observed samples, make some missing, change residuals
                    idx = np.argwhere(~miss)[::97]
                    g.positions[idx[:, 0], idx[:, 1]] += 0.37
                    idx = np.argwhere(~miss)[5::131]
                    g.positions[idx[:, 0], idx[:, 1]] = np.nan
                    if g.residuals is not None:
                        idx = np.argwhere(~miss)[7::53]
                        g.residuals[idx[:, 0], idx[:, 1]] *= 2.5
                if variant == 3:  # beyond an integer file's range, and exact zeros
                    idx = np.argwhere(~miss)[::211]
                    g.positions[idx[:3, 0], idx[:3, 1]] = 4e5
                    g.positions[idx[3:6, 0], idx[3:6, 1]] = 0.0
                if variant == 6:
                    g.labels = [x + "_x" for x in g.labels]
                if variant == 7:
                    g.extras = {}
                    idx = np.argwhere(miss)[:300]
                    g.positions[idx[:, 0], idx[:, 1]] = 1.5
                p = Path(d) / "o.c3d"
                c3d.write(g, p)
                data = p.read_bytes()
                verdict = _registry.readback_mismatch(c3d, g, p)
            out[(f, variant)] = (hashlib.sha256(data).hexdigest(), verdict, [str(x.message) for x in w])
        except Exception as e:
            out[(f, variant)] = ("error", type(e).__name__, str(e))
sys.stdout.buffer.write(pickle.dumps(out))
'''


def main() -> int:
    if len(sys.argv) != 3:
        sys.exit(__doc__.strip().splitlines()[-1].strip())
    data = Path(os.environ.get("MARKERFILL_DATA", ROOT.parent / "shared" / "data"))
    conf = Path(os.environ.get("MARKERFILL_CONFORMANCE", ROOT.parent / "shared" / "conformance"))
    files = sorted(glob.glob(str(data / "**" / "*.c3d"), recursive=True) + glob.glob(str(conf / "**" / "*.c3d"), recursive=True))
    got = []
    for tree in sys.argv[1:]:
        res = subprocess.run([sys.executable, "-c", CASES, *files], capture_output=True,
                             env={**os.environ, "PYTHONPATH": os.path.abspath(tree)})
        if res.returncode:
            sys.exit(f"{tree}: {res.stderr.decode().strip().splitlines()[-1]}")
        got.append(pickle.loads(res.stdout))
    a, b = got
    differ = [k for k in a if a[k] != b.get(k)]
    def count(res: dict) -> str:
        errors = sum(v[0] == "error" for v in res.values())
        mismatches = sum(v[0] != "error" and bool(v[1]) for v in res.values())
        return f"{errors} refused with an error, {mismatches} read-back mismatches"

    print(f"{len(files)} files, {len(a)} cases: {len(differ)} differ; first tree {count(a)}; second {count(b)}")
    for k in differ[:20]:
        print(f"  {k[0]} change {k[1]}:\n    {a[k]}\n    {b.get(k)}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
