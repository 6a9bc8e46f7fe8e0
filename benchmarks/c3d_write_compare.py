"""The C3D writer of two source trees on the same changes: output bytes, warnings and read-back verdicts.

For every C3D under $MARKERFILL_DATA and $MARKERFILL_CONFORMANCE (defaults ../shared/data,
../shared/conformance), read it and write 10 kinds of change through ``io.c3d.write``: none;
missing samples filled; observed samples moved, made missing and residuals changed; values beyond
the file's range and exact zeros; fills and changes together; fills read with
``zero_is_missing=False``; every label renamed (the ezc3d rebuild); no original bytes (a fresh
file); values beyond float32, negative zeros and infinite, huge, negative or NaN residuals; no
residuals at all.  Each tree runs in its own process (``PYTHONPATH``); a case differs when the bytes
written, the warnings or ``readback_mismatch``'s verdict differ.  The files written for the
fills (changes 1 and 4) are then changed on disk 6 ways (one step of 50 stored numbers, 20
coordinates moved, observed samples flagged or zero-coded, missing ones given a value, the file
cut short), and the read-back's verdict on each is compared too.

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
from markerfill.io import c3d, c3d_parse, _registry
out = {}
d = tempfile.mkdtemp()
for f in sys.argv[1:]:
    for variant in range(10):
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
                if variant == 8:  # beyond float32, negative zeros, infinite and huge residuals
                    idx = np.argwhere(~miss)[::173]
                    g.positions[idx[:3, 0], idx[:3, 1]] = 1e39
                    g.positions[idx[3:6, 0], idx[3:6, 1], 0] = -0.0
                    g.positions[idx[6:9, 0], idx[6:9, 1]] = 3.4028234e38
                    if g.residuals is not None:
                        for i, v in enumerate((np.inf, -np.inf, 1e300, -2.0, 0.4999, np.nan)):
                            g.residuals[idx[9 + 3 * i: 12 + 3 * i, 0], idx[9 + 3 * i: 12 + 3 * i, 1]] = v
                if variant == 9:  # no residuals, samples filled and moved
                    g.residuals = None
                    idx = np.argwhere(miss)[:200]
                    g.positions[idx[:, 0], idx[:, 1]] = 2.25
                    idx = np.argwhere(~miss)[::89]
                    g.positions[idx[:, 0], idx[:, 1]] -= 0.125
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
            continue
        if variant not in (1, 4):
            continue
        # the file on disk changed after the write: the read-back's verdict on each corruption
        for bad in range(6):
            try:
                info = c3d_parse.parse(data)
                buf = bytearray(data)
                words = c3d._Layout(info).words(buf)
                seen = np.argwhere(~g.missing)
                gone = np.argwhere(g.missing)
                pick = lambda a, n: a[np.random.default_rng(bad).permutation(len(a))[:n]]
                if bad == 0:  # one step of the stored number (an ulp of a float32, an int16 unit)
                    at = pick(seen, 50)
                    ints = words.view(words.dtype.str[0] + ("i4" if words.dtype.itemsize == 4 else "i2"))
                    ints[at[:, 0], at[:, 1], 0] += 1
                elif bad == 1:  # a coordinate moved by 25 steps of the storage (or 0.5 of a float's unit)
                    at = pick(seen, 20)
                    step = 0.5 if info.is_float else 25
                    if info.is_dec and info.is_float:
                        words[at[:, 0], at[:, 1], 1] ^= 0x10  # a fraction bit of the DEC word
                    else:
                        words[at[:, 0], at[:, 1], 1] += words.dtype.type(step)
                elif bad == 2:  # observed samples flagged missing (residual word -1)
                    at = pick(seen, 10)
                    words[at[:, 0], at[:, 1], 3] = words.dtype.type(-1) if not (info.is_dec and info.is_float) else 0xFFFFFFFF
                elif bad == 3:  # observed samples zero-coded
                    at = pick(seen, 10)
                    words[at[:, 0], at[:, 1], :3] = 0
                elif bad == 4:  # samples missing in the trial given a value
                    at = pick(gone, 10)
                    words[at[:, 0], at[:, 1], :] = words.dtype.type(1) if not (info.is_dec and info.is_float) else 0x4080
                else:  # cut short
                    buf = buf[: len(buf) * 2 // 3]
                q = Path(d) / "bad.c3d"
                q.write_bytes(bytes(buf))
                with warnings.catch_warnings(record=True) as w:
                    warnings.simplefilter("always")
                    verdict = _registry.readback_mismatch(c3d, g, q)
                out[(f, variant, "bad", bad)] = (hashlib.sha256(bytes(buf)).hexdigest(), verdict, [str(x.message) for x in w])
            except Exception as e:
                out[(f, variant, "bad", bad)] = ("error", type(e).__name__, str(e))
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
