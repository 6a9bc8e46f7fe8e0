"""Speed benchmark: fill time and peak memory per method along issue 15's axes, with the
fitted scaling exponent (time ~ size^b, least squares in log-log), the linear-algebra floor of
lwpca's gap pieces measured beside it, and the start-up of ``markerfill fill``.

Data are synthetic (:func:`markerfill.synthetic.make_trial`, the 41-marker body model), so the
sizes are free and the runs need no data files:

- ``gaps``: 1 -> 512 gaps of 20-120 frames on a 20 000-frame, 41-marker trial (per-gap cost);
- ``markers``: 41 -> 200 markers (copies of the body 2 m apart, seeded differently),
  2 000 frames, 8 gaps of 100 frames;
- ``frames``: 1 000 -> 500 000 frames, 41 markers, 8 gaps of 20-120 frames (work proportional
  to the trial);
- ``session``: a heavy real-size session: 26 markers, 10 000 frames, 800 gaps of 10-240 frames
  (about 38 % missing, the shape of issue 10's wheelchair trial);
- ``gap``: one gap on each of 4 markers, 10 -> 3 000 frames long, in a 6 000-frame trial.

Fills get no training trials (what ``markerfill fill`` does without ``--train``).  Time is the
fill alone (``FillReport.seconds``, the best of ``repeats`` runs; one run above ``big`` frames x
markers); peak memory is traced separately by ``tracemalloc`` (numpy reports its buffers to it)
over the whole :func:`markerfill.fill` call, copies included, and is also given as a multiple
of the positions array.  A method slower than ``cap_s`` at one size is not run at the larger
sizes of that sweep.

:func:`floor` times the linear algebra lwpca's pieces need at their own shapes (a weighted Gram
``(X * t²)ᵀ X`` and two ``eigh`` per map, shapes recorded from a real fill), and
:func:`startup` the wall time of ``python -m markerfill fill`` on a trial with no gap.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import tracemalloc
import warnings
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..filling import fill
from ..methods.base import method_class
from ..synthetic import make_trial, punch_gaps
from ..trial import Trial

__all__ = ["SWEEPS", "QUICK_SWEEPS", "run", "markdown", "floor", "startup", "exponent"]

SWEEPS = {
    "gaps": [1, 8, 32, 128, 512],
    "markers": [41, 82, 164, 200],
    "frames": [1000, 5000, 20000, 100000, 500000],
    "session": [800],
    "gap": [10, 30, 100, 300, 1000, 3000],
}
QUICK_SWEEPS = {"gaps": [1, 8, 32], "markers": [41, 82], "frames": [1000, 5000], "gap": [10, 100, 300]}


def _bodies(n_markers: int, n_frames: int, seed: int) -> Trial:
    """``n_markers`` columns of side-by-side copies of the 41-marker body (2 m apart in x)."""
    copies = int(np.ceil(n_markers / 41))
    parts = [make_trial(n_frames=n_frames, seed=seed + c) for c in range(copies)]
    if copies == 1:
        return parts[0].select_markers(range(n_markers))
    pos = np.concatenate([p.positions + [2000.0 * c, 0.0, 0.0] for c, p in enumerate(parts)], axis=1)
    labels = [f"{lab}_{c}" for c, p in enumerate(parts) for lab in p.labels]
    return Trial(pos[:, :n_markers], labels[:n_markers], parts[0].rate)


def make_case(sweep: str, size, seed: int = 1) -> tuple[Trial, np.ndarray]:
    """The gappy trial and its punched mask for one point of a sweep; sweep ``file``: the trial
    read from the file ``size`` with its own gaps (its missing mask)."""
    if sweep == "file":
        import warnings

        from .. import load

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            trial = load(size)
        return trial, trial.missing
    rng = np.random.default_rng(seed)
    if sweep == "gaps":
        return punch_gaps(make_trial(n_frames=20000, seed=seed), size, 20, 120, rng=rng)
    if sweep == "frames":
        return punch_gaps(make_trial(n_frames=size, seed=seed), 8, 20, 120, rng=rng)
    if sweep == "markers":
        return punch_gaps(_bodies(size, 2000, seed), 8, 100, 100, rng=rng)
    if sweep == "session":
        return punch_gaps(_bodies(26, 10000, seed), size, 10, 240, rng=rng)
    if sweep == "gap":
        truth = make_trial(n_frames=6000, seed=seed)
        gappy, mask = truth.copy(), np.zeros(truth.positions.shape[:2], dtype=bool)
        cols = rng.choice(truth.n_markers, size=4, replace=False)
        starts = rng.integers(1, 6000 - size - 1, size=4)
        for c, s in zip(cols, starts):
            mask[s : s + size, c] = True
        gappy.positions[mask] = np.nan
        return gappy, mask
    raise ValueError(f"unknown sweep {sweep!r}")


def _one(method: str, gappy: Trial, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, report = fill(gappy, method=method)
        best = min(best, report.seconds)
    return float(best)


def _peak_mib(method: str, gappy: Trial) -> float:
    tracemalloc.start()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fill(gappy, method=method)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / 2**20


def run(methods: Sequence[str], *, quick: bool = False, sweeps: dict | None = None, repeats: int = 3,
        cap_s: float = 60.0, big: int = 2_000_000, memory: bool = True,
        progress: Callable[[int, int], None] | None = None) -> list[dict]:
    """Rows ``{sweep, size, method, seconds, peak_mib, peak_ratio, missing, gaps}``; ``seconds``
    NaN = not run (cap).  ``peak_ratio``: traced peak over the positions array's size."""
    sweeps = sweeps or (QUICK_SWEEPS if quick else SWEEPS)
    for m in methods:
        method_class(m)
    total = sum(len(v) for v in sweeps.values()) * len(methods)
    rows, done = [], 0
    for sweep, sizes in sweeps.items():
        capped: set[str] = set()
        for size in sizes:
            gappy, mask = make_case(sweep, size)
            nbytes = gappy.positions.nbytes
            for m in methods:
                row = {"sweep": sweep, "size": size, "method": m, "missing": int(mask.sum()),
                       "frames": gappy.n_frames, "markers": gappy.n_markers,
                       "seconds": float("nan"), "peak_mib": float("nan"), "peak_ratio": float("nan")}
                if m not in capped:
                    t0 = time.perf_counter()
                    row["seconds"] = _one(m, gappy, repeats if gappy.positions[..., 0].size <= big else 1)
                    if time.perf_counter() - t0 > cap_s:
                        capped.add(m)
                    if memory:
                        row["peak_mib"] = _peak_mib(m, gappy)
                        row["peak_ratio"] = row["peak_mib"] * 2**20 / nbytes
                rows.append(row)
                done += 1
                if progress:
                    progress(done, total)
    return rows


# -- the linear-algebra floor of lwpca's pieces ----------------------------------------------
def _lwpca_modules(name: str = "_mapping") -> list:
    import importlib
    import pkgutil

    root = importlib.import_module("markerfill.methods.lwpca")
    mods = [root]
    for info in pkgutil.iter_modules(getattr(root, "__path__", [])):
        mods.append(importlib.import_module(f"{root.__name__}.{info.name}"))
    return [m for m in mods if hasattr(m, name)]


def lwpca_shapes(gappy: Trial, **options) -> tuple[list[tuple[int, int]], float]:
    """The (rows, columns) of every weighted Gram lwpca builds for this fill (one per map), and
    the fill's time (s).  Recorded by wrapping ``_eigh_pairs`` (every map's ``eigh``, whatever
    path builds the map; in older trees ``_mapping``) and reading the Gram's rows from the
    piece's frame: ``n_use``, or, in older trees, ``xu`` (the rows themselves)."""
    shapes: list[tuple[int, int]] = []
    patched = []
    name = "_eigh_pairs" if _lwpca_modules("_eigh_pairs") else "_mapping"
    for mod in _lwpca_modules(name):
        orig = getattr(mod, name)

        def wrapper(ga, gz, *rest, _orig=orig):
            frame = sys._getframe(1)
            while frame is not None and "n_use" not in frame.f_locals and "xu" not in frame.f_locals:
                frame = frame.f_back  # (_mapping's eigh: its caller holds the rows)
            caller = frame.f_locals if frame is not None else {}
            xu = caller.get("xu")
            # rows of the Gram: n_use, or xu's (rows, d) / (members, rows, d) with the Grams stacked
            rows = caller.get("n_use", int(xu.shape[-2]) if xu is not None else -1)
            for _ in range(ga.shape[0] if ga.ndim == 3 else 1):
                shapes.append((int(rows), int(ga.shape[-1])))
            return _orig(ga, gz, *rest)

        setattr(mod, name, wrapper)
        patched.append((mod, orig))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, rep = fill(gappy, method="lwpca", **options)
    finally:
        for mod, orig in patched:
            setattr(mod, name, orig)
    return shapes, rep.seconds


def floor_seconds(shapes: Sequence[tuple[int, int]], repeats: int = 3, seed: int = 0) -> float:
    """Time (s) of the linear algebra alone for these maps: per (rows, d), a weighted Gram
    ``(T X)ᵀ (T X)`` of a random (rows, d) X (the rows scaled by their weight t, the product of a
    matrix with its transpose: BLAS syrk, as lwpca computes it) and two ``eigh`` of (d, d); best
    of ``repeats``."""
    rng = np.random.default_rng(seed)
    cache: dict[tuple[int, int], float] = {}
    total = 0.0
    for rows, d in shapes:
        key = (max(rows, d), d)
        if key not in cache:
            x = rng.standard_normal(key)
            t = np.sqrt(rng.uniform(0.1, 1.0, key[0]))
            best = np.inf
            for _ in range(repeats):
                t0 = time.perf_counter()
                xs = x * t[:, None]
                c = xs.T @ xs
                np.linalg.eigh(c)
                np.linalg.eigh(c * 0.5)
                best = min(best, time.perf_counter() - t0)
            cache[key] = best
        total += cache[key]
    return total


def floor(sizes: Sequence[int] = (8, 512), repeats: int = 3) -> list[dict]:
    """Per size of the ``gaps`` sweep: lwpca's time, the floor, maps and gaps; and the marginal
    cost per gap between the first and last size against the floor per gap there."""
    out = []
    for size in sizes:
        gappy, _ = make_case("gaps", size)
        best, shapes = np.inf, []
        for _ in range(repeats):
            shapes, sec = lwpca_shapes(gappy)
            best = min(best, sec)
        fl = floor_seconds(shapes, repeats)
        d = np.array([s[1] for s in shapes]) if shapes else np.zeros(1)
        r = np.array([s[0] for s in shapes]) if shapes else np.zeros(1)
        out.append({"gaps": size, "seconds": best, "floor_s": fl, "maps": len(shapes),
                    "median_rows": float(np.median(r)), "median_d": float(np.median(d))})
    return out


# -- start-up ------------------------------------------------------------------------------
def startup(repeats: int = 5, path: str | Path | None = None) -> dict:
    """Wall time (s, best of ``repeats`` fresh processes) of ``python -m markerfill fill IN -o OUT
    -q`` on a trial with no gap (``path``, default a 5 202-frame synthetic C3D), and what the import
    took (``python -X importtime``: markerfill's cumulative import, and whether scipy,
    scipy.interpolate and the lwpca module were imported).

    Measured two ways: ``wall_s`` with markerfill's bytecode cached, as for an installed package
    (``PYTHONDONTWRITEBYTECODE`` removed from the environment and one run first, which writes
    the ``__pycache__`` files), and ``wall_compiled_s`` on a copy of the package without
    ``__pycache__`` under ``PYTHONDONTWRITEBYTECODE=1`` (every start compiles markerfill's
    modules; the libraries keep their caches).  ``python_s`` is a bare ``python -c pass``,
    ``numpy_s`` ``python -c "import numpy"`` (best of 3 each)."""
    import shutil

    from ..io import save

    src_root = Path(__file__).resolve().parents[2]
    rest = os.environ.get("PYTHONPATH", "")
    cached = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    cached["PYTHONPATH"] = str(src_root) + os.pathsep + rest

    def best(argv, env, n):
        walls = []
        for _ in range(n):
            t0 = time.perf_counter()
            subprocess.run(argv, env=env, check=True, capture_output=True)
            walls.append(time.perf_counter() - t0)
        return walls

    with tempfile.TemporaryDirectory() as tmp:
        if path is None:
            path = Path(tmp) / "nogap.c3d"
            save(make_trial(n_frames=5202, seed=3), path)
        cmd = [sys.executable, "-m", "markerfill", "fill", str(path), "-o", str(Path(tmp) / "out.c3d"), "-q"]
        shutil.copytree(src_root / "markerfill", Path(tmp) / "src" / "markerfill",
                        ignore=shutil.ignore_patterns("__pycache__"))
        compiled = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1",
                    "PYTHONPATH": str(Path(tmp) / "src") + os.pathsep + rest}
        best(cmd, cached, 1)  # writes the bytecode cache
        walls = best(cmd, cached, repeats)
        walls_compiled = best(cmd, compiled, repeats)
        res = subprocess.run([sys.executable, "-X", "importtime", *cmd[1:]], env=cached, check=True,
                             capture_output=True, text=True)
        bare = min(best([sys.executable, "-c", "pass"], cached, 3))
        with_numpy = min(best([sys.executable, "-c", "import numpy"], cached, 3))
    cum = {}
    for line in res.stderr.splitlines():
        parts = line.split("|")
        if len(parts) == 3 and parts[1].strip().isdigit():
            cum[parts[2].strip()] = int(parts[1]) / 1e6
    return {"wall_s": min(walls), "median_s": float(np.median(walls)),
            "wall_compiled_s": min(walls_compiled), "median_compiled_s": float(np.median(walls_compiled)),
            "python_s": bare, "numpy_s": with_numpy,
            "import_markerfill_s": cum.get("markerfill", float("nan")),
            "import_cli_s": cum.get("markerfill.cli", float("nan")),
            "scipy": any(k == "scipy" or k.startswith("scipy.") for k in cum),
            "scipy_interpolate": "scipy.interpolate" in cum,
            "lwpca_imported": any(k.startswith("markerfill.methods.lwpca") for k in cum)}


def exponent(sizes, seconds) -> float:
    """Slope b of log(seconds) = a + b log(size) over the finite points (NaN with < 2)."""
    x, y = np.asarray(sizes, float), np.asarray(seconds, float)
    ok = np.isfinite(y) & (y > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


_WHAT = {"gaps": "gaps (20 000 frames, 41 markers, gaps of 20-120 frames)",
         "markers": "markers (2 000 frames, 8 gaps of 100 frames; bodies 2 m apart)",
         "frames": "trial length (frames; 41 markers, 8 gaps of 20-120 frames)",
         "session": "a heavy session (26 markers, 10 000 frames, gaps of 10-240 frames, ~38 % missing)",
         "gap": "gap length (frames; 4 gaps in a 6 000-frame trial, 41 markers)"}


def markdown(rows: list[dict], floor_rows: list[dict] | None = None, start: dict | None = None) -> str:
    """One table per sweep (seconds per fill; exponent; peak memory), then the floor and start-up."""
    from .report import environment_lines

    methods = list(dict.fromkeys(r["method"] for r in rows))
    out = ["# markerfill bench --speed", ""] + [f"{line}  " for line in environment_lines()] + [""]
    for sweep in dict.fromkeys(r["sweep"] for r in rows):
        rs = [r for r in rows if r["sweep"] == sweep]
        sizes = list(dict.fromkeys(r["size"] for r in rs))
        out += [f"## Fill time (s) vs {_WHAT.get(sweep, sweep)}", "",
                "| size | " + " | ".join(methods) + " |", "|---:|" + "---:|" * len(methods)]
        cell = {(r["size"], r["method"]): r for r in rs}
        for size in sizes:
            vals = []
            for m in methods:
                s = cell[(size, m)]["seconds"]
                vals.append("not run (cap)" if not np.isfinite(s) else f"{s:.4f}")
            out.append(f"| {size} | " + " | ".join(vals) + " |")
        if len(sizes) > 1:
            exps = [exponent(sizes, [cell[(s, m)]["seconds"] for s in sizes]) for m in methods]
            out.append("| **exponent b** | " + " | ".join("n/a" if not np.isfinite(b) else f"{b:.2f}" for b in exps) + " |")
        peaks = []
        for m in methods:
            done = [cell[(s, m)] for s in sizes if np.isfinite(cell[(s, m)]["peak_mib"])]
            peaks.append(f"{done[-1]['peak_mib']:.1f} ({done[-1]['peak_ratio']:.1f}×) @ {done[-1]['size']}"
                         if done else "n/a")
        out.append("| **peak MiB (× positions) @ size** | " + " | ".join(peaks) + " |")
        out.append("")
    if floor_rows:
        out += ["## lwpca per gap against the linear-algebra floor (gaps sweep)", "",
                "| gaps | lwpca s | floor s | maps | median rows × columns |", "|---:|---:|---:|---:|---|"]
        for f in floor_rows:
            out.append(f"| {f['gaps']} | {f['seconds']:.3f} | {f['floor_s']:.3f} | {f['maps']} | "
                       f"{f['median_rows']:.0f} × {f['median_d']:.0f} |")
        if len(floor_rows) > 1:
            a, b = floor_rows[0], floor_rows[-1]
            per_gap = (b["seconds"] - a["seconds"]) / (b["gaps"] - a["gaps"])
            per_floor = (b["floor_s"] - a["floor_s"]) / (b["gaps"] - a["gaps"])
            out += ["", f"Marginal per gap ({a['gaps']} → {b['gaps']} gaps): lwpca {per_gap * 1e3:.1f} ms, "
                        f"floor {per_floor * 1e3:.1f} ms: **{per_gap / per_floor:.1f}× the floor**."]
        out.append("")
    if start:
        out += ["## Start-up: `python -m markerfill fill` on a 5 202-frame trial with no gap", "",
                f"- wall {start['wall_s']:.3f} s best (median {start['median_s']:.3f} s) with markerfill's bytecode cached "
                f"(an installed package); {start['wall_compiled_s']:.3f} s (median {start['median_compiled_s']:.3f} s) "
                f"compiling it at every start; bare Python {start['python_s']:.3f} s, `import numpy` {start['numpy_s']:.3f} s",
                f"- importing markerfill {start['import_markerfill_s']:.3f} s, the CLI {start['import_cli_s']:.3f} s "
                f"(`-X importtime`); scipy imported: {start['scipy']}; scipy.interpolate: {start['scipy_interpolate']}; "
                f"lwpca imported: {start['lwpca_imported']}", ""]
    out.append("Time ~ size^b fitted by least squares in log-log over the sizes run.  "
               "Peak memory: tracemalloc peak of one `markerfill.fill` call (numpy buffers included), MiB, "
               "and as a multiple of the positions array.")
    return "\n".join(out)
