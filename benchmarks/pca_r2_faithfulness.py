"""pca-r2 in scenario R beside the public port of PCA_R2, with variants that probe the gap.

Usage: ``python benchmarks/pca_r2_faithfulness.py [TRIALS]`` (default 20 trials per file, the
benchmark's own seeds, base seed 0).  Variants, each on the same gappy trials:

- ``pca-r2``: the method with its published defaults, as ``markerfill bench`` runs it;
- ``flat weights``: width 200 m instead of 200 mm (what a port fed the tennis file's metres
  without conversion would compute: every weight ~1);
- ``no origin``: without the moving coordinate system of step 1;
- ``+ duplicates``: HDM05 only, the three unlabelled points (duplicates of LFHD, CLAV, LFWT)
  kept as predictors, as a port that does not drop them would.
"""

from __future__ import annotations

import sys

import numpy as np

import markerfill
from markerfill.bench import errors, load_truth, protocol
from markerfill.bench.runner import default_data_dir
from markerfill.methods.pca_r2 import PCAR2
from markerfill.trial import Trial

#: e3d (mm) of the public port in scenario R, measured on this project's machine (issue 4);
#: a reference to compare with, not a figure of ours
PORT_R_E3D = {"cmu/135_02.c3d": 10.0, "cmu/85_12.c3d": 13.0, "hdm05/HDM_mm_01-02_03_120.c3d": 13.7,
              "pig/tennis_serve.c3d": 12.5}


def measure(trials: int = 20, data=None) -> list[dict]:
    data = default_data_dir() if data is None else data
    out = []
    for key, port in PORT_R_E3D.items():
        path = data / key
        if not path.exists():
            continue
        truth = load_truth(path)
        raw = markerfill.load(path).in_mm()
        dup = None
        if not raw.fillable.all():
            labels = [f"DUP{i}" if not ok else lab for i, (lab, ok) in enumerate(zip(raw.labels, raw.fillable))]
            dup = Trial(raw.positions, labels, raw.rate, "mm", raw.first_frame)
            cols = np.flatnonzero(raw.fillable)
        res = {"pca-r2": [], "flat weights": [], "no origin": [], "+ duplicates": []}
        for i in range(trials):
            seed = protocol.trial_seed(0, key, "R", "self", i)
            case = protocol.make_case(truth, key, "R", "self", i, seed)
            for name, method in (("pca-r2", PCAR2()), ("flat weights", PCAR2(width=2e5)),
                                 ("no origin", PCAR2(origin=False))):
                filled, _ = markerfill.fill(case.gappy, method=method)
                res[name].append(errors(filled.positions, case.truth, case.mask)["e3d"])
            if dup is not None:
                g = dup.copy()
                sub = g.positions[:, cols]
                sub[case.mask] = np.nan
                g.positions[:, cols] = sub
                filled, _ = markerfill.fill(g, method="pca-r2", markers=truth.labels)
                res["+ duplicates"].append(errors(filled.positions[:, cols], case.truth, case.mask)["e3d"])
        row = {"file": key, "port": port, "trials": trials}
        for name, v in res.items():
            v = np.array(v)
            row[name] = float(v.mean()) if v.size else float("nan")
            row[name + " sem"] = float(v.std() / np.sqrt(v.size)) if v.size else float("nan")
        out.append(row)
    return out


def markdown(rows: list[dict]) -> str:
    lines = ["| file | public port | pca-r2 (± s.e.) | ours / port | flat weights | no origin | + duplicates |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        dup = "–" if not np.isfinite(r["+ duplicates"]) else f"{r['+ duplicates']:.1f}"
        lines.append(f"| {r['file']} | {r['port']:.1f} | {r['pca-r2']:.1f} ± {r['pca-r2 sem']:.1f} | "
                     f"{r['pca-r2'] / r['port']:.2f} | {r['flat weights']:.1f} | {r['no origin']:.1f} | {dup} |")
    n = rows[0]["trials"] if rows else 0
    lines += ["", f"e3d in mm, mean over {n} trials of scenario R (benchmark seeds, base seed 0); "
              "`python benchmarks/pca_r2_faithfulness.py " + str(n) + "`."]
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown(measure(int(sys.argv[1]) if len(sys.argv) > 1 else 20)))
