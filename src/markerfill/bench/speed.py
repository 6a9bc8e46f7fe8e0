"""Speed benchmark: fill time and peak memory per method as the trial, the marker count and the
gap length grow, with the fitted scaling exponent (time ~ size^b, least squares in log-log).

Data are synthetic (:func:`markerfill.synthetic.make_trial`, the 41-marker body model), so the
sizes are free and the runs need no data files:

- ``frames``: 400 -> 50 000 frames, 41 markers, one gap of 20-120 frames per 250 frames
  (the work grows with the trial);
- ``markers``: 10 -> 164 markers (copies of the body, seeded differently, side by side),
  2 000 frames, 8 gaps of 100 frames;
- ``gap``: one gap on each of 4 markers, 10 -> 3 000 frames long, in a 6 000-frame trial.

Methods that learn get 4 training windows of 400 frames (another seed).  Time is the fill
alone (``FillReport.seconds``, the best of ``repeats`` runs); peak memory is traced separately
by ``tracemalloc`` (numpy reports its buffers to it) so tracing does not slow the timed runs.
A method slower than ``cap_s`` at one size is not run at the larger sizes of that sweep.
"""

from __future__ import annotations

import time
import tracemalloc
import warnings
from typing import Callable, Sequence

import numpy as np

from ..filling import fill
from ..methods.base import method_class
from ..synthetic import make_trial, punch_gaps
from ..trial import Trial

__all__ = ["SWEEPS", "QUICK_SWEEPS", "run", "markdown"]

SWEEPS = {
    "frames": [400, 1000, 2500, 6000, 15000, 50000],
    "markers": [10, 20, 41, 82, 164],
    "gap": [10, 30, 100, 300, 1000, 3000],
}
QUICK_SWEEPS = {"frames": [400, 1000, 2500], "markers": [10, 20, 41], "gap": [10, 100, 300]}


def _trial(sweep: str, size: int, seed: int = 1) -> tuple[Trial, np.ndarray]:
    rng = np.random.default_rng(seed)
    if sweep == "frames":
        truth = make_trial(n_frames=size, seed=seed)
        return punch_gaps(truth, max(2, size // 250), 20, 120, rng=rng)
    if sweep == "markers":
        copies = int(np.ceil(size / 41))
        parts = [make_trial(n_frames=2000, seed=seed + c) for c in range(copies)]
        pos = np.concatenate([p.positions + [2000.0 * c, 0.0, 0.0] for c, p in enumerate(parts)], axis=1)
        labels = [f"{lab}_{c}" for c, p in enumerate(parts) for lab in p.labels]
        truth = Trial(pos[:, :size], labels[:size], parts[0].rate)
        return punch_gaps(truth, 8, 100, 100, rng=rng)
    if sweep == "gap":
        truth = make_trial(n_frames=6000, seed=seed)
        gappy, mask = truth.copy(), np.zeros(truth.missing.shape, dtype=bool)
        cols = rng.choice(truth.n_markers, size=4, replace=False)
        starts = rng.integers(1, 6000 - size - 1, size=4)
        for c, s in zip(cols, starts):
            mask[s : s + size, c] = True
        gappy.positions[mask] = np.nan
        return gappy, mask
    raise ValueError(f"unknown sweep {sweep!r}")


def _training(trial: Trial) -> list[Trial]:
    """4 windows of 400 frames of another seed, built the way the trial's columns were."""
    n = trial.n_markers
    copies = int(np.ceil(n / 41))
    parts = [make_trial(n_frames=1600, seed=99 + c) for c in range(copies)]
    pos = np.concatenate([p.positions + [2000.0 * c, 0.0, 0.0] for c, p in enumerate(parts)], axis=1)
    src = Trial(pos[:, :n], list(trial.labels), trial.rate)
    return [src.select_frames(400 * k, 400 * (k + 1)) for k in range(4)]


def _one(method: str, gappy: Trial, train: list[Trial], repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, report = fill(gappy, method=method, train=train)
        best = min(best, report.seconds)
    return float(best)


def _peak_mib(method: str, gappy: Trial, train: list[Trial]) -> float:
    tracemalloc.start()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fill(gappy, method=method, train=train)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / 2**20


def run(methods: Sequence[str], *, quick: bool = False, sweeps: dict | None = None, repeats: int = 3,
        cap_s: float = 60.0, progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """Rows ``{sweep, size, method, seconds, peak_mib, missing}``; ``seconds`` NaN = not run (cap)."""
    sweeps = sweeps or (QUICK_SWEEPS if quick else SWEEPS)
    for m in methods:
        method_class(m)
    total = sum(len(v) for v in sweeps.values()) * len(methods)
    rows, done = [], 0
    for sweep, sizes in sweeps.items():
        capped: set[str] = set()
        for size in sizes:
            gappy, mask = _trial(sweep, size)
            train = _training(gappy)
            for m in methods:
                row = {"sweep": sweep, "size": size, "method": m, "missing": int(mask.sum()),
                       "seconds": float("nan"), "peak_mib": float("nan")}
                if m not in capped:
                    tr = train if method_class(m).uses_training else []
                    t0 = time.perf_counter()
                    row["seconds"] = _one(m, gappy, tr, repeats if size <= 6000 else 1)
                    if time.perf_counter() - t0 > cap_s:
                        capped.add(m)
                    row["peak_mib"] = _peak_mib(m, gappy, tr)
                rows.append(row)
                done += 1
                if progress:
                    progress(done, total)
    return rows


def exponent(sizes, seconds) -> float:
    """Slope b of log(seconds) = a + b log(size) over the finite points (NaN with < 2)."""
    x, y = np.asarray(sizes, float), np.asarray(seconds, float)
    ok = np.isfinite(y) & (y > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def markdown(rows: list[dict]) -> str:
    """One table per sweep (seconds per fill; exponent; peak memory at the largest size run)."""
    from .report import environment_lines

    methods = list(dict.fromkeys(r["method"] for r in rows))
    out = ["# markerfill bench --speed", ""] + [f"{line}  " for line in environment_lines()] + [""]
    what = {"frames": "trial length (frames; 41 markers, one 20-120-frame gap per 250 frames)",
            "markers": "markers (2 000 frames, 8 gaps of 100 frames)",
            "gap": "gap length (frames; 4 gaps in a 6 000-frame trial, 41 markers)"}
    for sweep in dict.fromkeys(r["sweep"] for r in rows):
        rs = [r for r in rows if r["sweep"] == sweep]
        sizes = list(dict.fromkeys(r["size"] for r in rs))
        out += [f"## Fill time (s) vs {what.get(sweep, sweep)}", "",
                "| size | " + " | ".join(methods) + " |", "|---:|" + "---:|" * len(methods)]
        cell = {(r["size"], r["method"]): r for r in rs}
        for size in sizes:
            vals = []
            for m in methods:
                s = cell[(size, m)]["seconds"]
                vals.append("not run (cap)" if not np.isfinite(s) else f"{s:.4f}")
            out.append(f"| {size} | " + " | ".join(vals) + " |")
        exps = [exponent(sizes, [cell[(s, m)]["seconds"] for s in sizes]) for m in methods]
        out.append("| **exponent b** | " + " | ".join("n/a" if not np.isfinite(b) else f"{b:.2f}" for b in exps) + " |")
        peaks = []
        for m in methods:
            done = [cell[(s, m)] for s in sizes if np.isfinite(cell[(s, m)]["peak_mib"])]
            peaks.append(f"{done[-1]['peak_mib']:.1f} @ {done[-1]['size']}" if done else "n/a")
        out.append("| **peak MiB @ size** | " + " | ".join(peaks) + " |")
        out.append("")
    out.append("Time ~ size^b fitted by least squares in log-log over the sizes run.  "
               "Peak memory: tracemalloc peak of one fill (numpy buffers included), MiB.")
    return "\n".join(out)
