"""How often PROTOCOL.md's jump count flags the *true* values (written into the punched samples): docs/selection.md section 2.

Run: PYTHONPATH=src python benchmarks/true_jumps.py  (MARKERFILL_DATA / MARKERFILL_CONFORMANCE as for the bench).
Or  PYTHONPATH=src python benchmarks/true_jumps.py BENCH_OUT_DIR: the same count on the exact trials of a finished
`markerfill bench` run (its trials.csv; e.g. --real-gaps), beside which its methods' jumps can be read."""
import os
DATA = os.environ.get("MARKERFILL_DATA", "../shared/data")
CONF = os.environ.get("MARKERFILL_CONFORMANCE", "../shared/conformance")
import numpy as np, sys
from pathlib import Path
from markerfill.bench import runner, protocol
from markerfill.constraints import plausibility_counts
def from_bench(out_dir):
    """The true values' jump count on the trials of a finished bench run, per file."""
    res = runner.load_result(out_dir)
    found, _ = runner.real_gap_files()
    for k in {r["file"] for r in res.rows} - set(res.paths):  # real-gap trials outside the data folder
        res.paths.update({k: str(p) for p in found if str(p).endswith(k.split("/", 1)[-1])})
    agg = {}
    for r in (r for r in res.rows if r["method"] == res.rows[0]["method"]):
        case = runner.rebuild_case(res, r)
        filled = case.gappy.positions.copy(); filled[case.mask] = case.truth[case.mask]
        pc = plausibility_counts(case.gappy.positions, filled)
        a = agg.setdefault((r["file"], r["scenario"]), [0, 0]); a[0] += pc["jumps"]; a[1] += pc["filled"]
    for (f, sc), (j, n) in agg.items():
        print(f, sc, "true values counted as jumps:", j, "of", n, "punched samples", f"{100*j/max(n,1):.2f}%")


if len(sys.argv) > 1:
    from_bench(sys.argv[1])
    sys.exit(0)
for path, sc in [(f"{DATA}/cmu/135_02.c3d", "S1"), (f"{DATA}/cmu/135_02.c3d", "M3"), (f"{DATA}/hdm05/HDM_mm_01-02_03_120.c3d", "S1"),
                 (f"{CONF}/c3d-org/sample09/PlugInC3D.c3d", "T"), (f"{CONF}/c3d-org/sample02/pc_real.c3d", "T"), (f"{CONF}/c3d-org/sample10/TYPE-2.C3D", "T")]:
    truth = runner.load_truth(Path(path))
    tot = [0, 0]
    for i in range(5):
        case = protocol.make_case(truth, Path(path).name, sc, "self", i, 77 + i)
        t = np.where(case.mask[:, :, None], case.truth, np.nan)  # truth only at the scored samples
        filled = case.gappy.positions.copy(); filled[case.mask] = case.truth[case.mask]
        pc = plausibility_counts(case.gappy.positions, filled)
        tot[0] += pc["jumps"]; tot[1] += pc["filled"]
    print(Path(path).name, sc, "true values counted as jumps:", tot[0], "of", tot[1], f"{100*tot[0]/max(tot[1],1):.2f}%")
