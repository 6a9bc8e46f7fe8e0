"""Summaries and files of a benchmark run: trials.csv, summary.csv, summary.md.

Per (file, scenario, setting, method) cell: the mean of each error figure over the trials whose
fill produced any value, the median of ``seconds``, and the counts of scored, unfilled and
failed samples/trials, so nothing a method failed at disappears from the table.
"""

from __future__ import annotations

import csv
import datetime as _dt
import math
import platform
from pathlib import Path
from typing import Sequence

import numpy as np

from . import protocol
from .metrics import METRICS, PLAUSIBILITY
from .runner import COLUMNS, BenchResult

__all__ = ["SUMMARY_COLUMNS", "summarise", "markdown", "write_csv", "write_all", "environment_lines"]

SUMMARY_COLUMNS = ("file", "scenario", "setting", "method", "trials", *METRICS, "seconds",
                   "missing", "unfilled", "unfilled_pct", "failed", *PLAUSIBILITY, "implausible_pct")


def _cell_key(row) -> tuple:
    return (row["file"], row["scenario"], row["setting"])


def summarise(rows: Sequence[dict]) -> list[dict]:
    """One row per (file, scenario, setting, method), in first-seen order."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(_cell_key(r) + (r["method"],), []).append(r)
    out = []
    for (file, scenario, setting, method), rs in groups.items():
        s = {"file": file, "scenario": scenario, "setting": setting, "method": method, "trials": len(rs)}
        for m in METRICS:
            vals = np.array([r[m] for r in rs], dtype=float)
            vals = vals[np.isfinite(vals)]
            s[m] = float(vals.mean()) if vals.size else float("nan")
        secs = np.array([r["seconds"] for r in rs], dtype=float)
        secs = secs[np.isfinite(secs)]
        s["seconds"] = float(np.median(secs)) if secs.size else float("nan")
        s["missing"] = int(sum(r["missing"] for r in rs))
        s["unfilled"] = int(sum(r["unfilled"] for r in rs))
        s["unfilled_pct"] = 100.0 * s["unfilled"] / s["missing"] if s["missing"] else 0.0
        s["failed"] = int(sum(bool(r.get("error")) for r in rs))
        for k in PLAUSIBILITY:
            s[k] = int(sum(int(r.get(k) or 0) for r in rs))
        s["implausible_pct"] = 100.0 * (s["outside"] + s["jumps"]) / s["filled"] if s["filled"] else 0.0
        out.append(s)
    return out


def write_csv(rows: Sequence[dict], path: Path, columns: Sequence[str]) -> Path:
    """Rows as CSV with the given columns (floats written with repr precision)."""
    path = Path(path)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow([_csv_value(r.get(c, "")) for c in columns])
    return path


def _csv_value(v):
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    return v


def environment_lines() -> list[str]:
    """Package version, Python, numpy, machine: printed with every result."""
    from .. import __version__
    from ..methods.lwpca import kernels

    return [
        f"markerfill {__version__}, Python {platform.python_version()}, numpy {np.__version__}; {kernels.describe()}",
        f"machine: {platform.machine()} {platform.processor() or ''} {platform.system()} "
        f"{platform.release()}, {_cpu_count()} CPUs".replace("  ", " "),
    ]


def _cpu_count() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _fmt(v: float, digits: int = 2) -> str:
    return "n/a" if not np.isfinite(v) else f"{v:.{digits}f}"


def _cell_text(s: dict, metric: str, digits: int) -> str:
    text = _fmt(s[metric], digits)
    notes = []
    if s["unfilled"]:
        notes.append(f"{s['unfilled_pct']:.0f}% unfilled")
    if s["failed"]:
        notes.append(f"{s['failed']} failed")
    return f"{text} ({', '.join(notes)})" if notes else text


def _table(summary: list[dict], methods: list[str], metric: str, digits: int) -> list[str]:
    """Per-cell table: one line per (file, scenario, setting), one column per method; best bold."""
    cells: dict[tuple, dict[str, dict]] = {}
    for s in summary:
        cells.setdefault(_cell_key(s), {})[s["method"]] = s
    lines = ["| file | scenario | setting | " + " | ".join(methods) + " | best |",
             "|---|---|---|" + "---:|" * len(methods) + "---|"]
    for key, by_method in cells.items():
        best = _best(by_method, metric)
        parts = []
        for m in methods:
            s = by_method.get(m)
            if s is None:
                parts.append("–")
                continue
            text = _cell_text(s, metric, digits)
            parts.append(f"**{text}**" if m in best else text)
        lines.append(f"| {key[0]} | {key[1]} | {key[2]} | " + " | ".join(parts) + f" | {', '.join(best) or 'n/a'} |")
    return lines


def _plausibility_table(summary: list[dict], methods: list[str]) -> list[str]:
    """Per cell and method: outside / jumps as % of the filled samples, flagged past 0.1 %."""
    cells: dict[tuple, dict[str, dict]] = {}
    for s in summary:
        cells.setdefault(_cell_key(s), {})[s["method"]] = s
    lines = ["| file | scenario | setting | " + " | ".join(methods) + " |",
             "|---|---|---|" + "---:|" * len(methods)]
    for key, by_method in cells.items():
        parts = []
        for m in methods:
            s = by_method.get(m)
            if s is None or not s["filled"]:
                parts.append("–")
                continue
            o, j = (100.0 * s[k] / s["filled"] for k in ("outside", "jumps"))
            text = f"{o:.2g} / {j:.2g}"
            parts.append(text if s["implausible_pct"] <= 0.1 else f"{text} ⚠")
        lines.append(f"| {key[0]} | {key[1]} | {key[2]} | " + " | ".join(parts) + " |")
    return lines


def _best(by_method: dict[str, dict], metric: str) -> list[str]:
    """Methods with the lowest figure among those that filled every scored sample."""
    eligible = {m: s[metric] for m, s in by_method.items()
                if np.isfinite(s[metric]) and s["unfilled"] == 0 and s["failed"] == 0}
    if not eligible:
        return []
    low = min(eligible.values())
    return [m for m, v in eligible.items() if v == low]


def _overview(summary: list[dict], methods: list[str]) -> list[str]:
    """e3d by scenario and setting, mean over the files of each cell, plus wins per method."""
    agg: dict[tuple, dict[str, list[float]]] = {}
    for s in summary:
        agg.setdefault((s["scenario"], s["setting"]), {}).setdefault(s["method"], []).append(s["e3d"])
    order = {sc: i for i, sc in enumerate(protocol.SCENARIOS)}
    lines = ["| scenario | setting | files | " + " | ".join(methods) + " |",
             "|---|---|---:|" + "---:|" * len(methods)]
    for (sc, st) in sorted(agg, key=lambda k: (order.get(k[0], 99), protocol.SETTINGS.index(k[1]))):
        vals = agg[(sc, st)]
        nfiles = max(len(v) for v in vals.values())
        means = {m: (float(np.mean(v)) if v and np.isfinite(v).all() else float("nan")) for m, v in vals.items()}
        finite = [v for v in means.values() if np.isfinite(v)]
        low = min(finite) if finite else None
        parts = []
        for m in methods:
            v = means.get(m, float("nan"))
            t = _fmt(v)
            parts.append(f"**{t}**" if low is not None and v == low else t)
        lines.append(f"| {sc} | {st} | {nfiles} | " + " | ".join(parts) + " |")
    return lines


def _wins(summary: list[dict], methods: list[str]) -> list[str]:
    cells: dict[tuple, dict[str, dict]] = {}
    for s in summary:
        cells.setdefault(_cell_key(s), {})[s["method"]] = s
    won = {m: [] for m in methods}
    last = {m: [] for m in methods}
    for key, by_method in cells.items():
        for m in _best(by_method, "e3d"):
            won[m].append(key)
        finite = {m: s["e3d"] for m, s in by_method.items() if np.isfinite(s["e3d"])}
        if len(finite) > 1:
            worst = max(finite.values())
            last.update({m: last[m] + [key] for m, v in finite.items() if v == worst})
    # by scenario/setting, over the files of each: best and worst mean e3d among the methods
    # that filled every scored sample of every file
    groups: dict[str, dict[str, list[dict]]] = {}
    for s in summary:
        groups.setdefault(f"{s['scenario']}/{s['setting']}", {}).setdefault(s["method"], []).append(s)
    best_in = {m: [] for m in methods}
    worst_in = {m: [] for m in methods}
    for g, by_method in groups.items():
        means = {m: float(np.mean([s["e3d"] for s in ss])) for m, ss in by_method.items()
                 if all(s["unfilled"] == 0 and s["failed"] == 0 and np.isfinite(s["e3d"]) for s in ss)}
        if len(means) > 1:
            lo, hi = min(means.values()), max(means.values())
            for m, v in means.items():
                if v == lo:
                    best_in[m].append(g)
                if v == hi:
                    worst_in[m].append(g)
    lines = ["| method | cells won (lowest e3d; ties count for each) | cells last | best in (mean over files) "
             "| worst in (mean over files) | unfilled or failed in |", "|---|---:|---:|---|---|---|"]
    for m in methods:
        bad = sorted({f"{s['scenario']}/{s['setting']}" for s in summary
                      if s["method"] == m and (s["unfilled"] or s["failed"])})
        lines.append(f"| {m} | {len(won[m])} of {len(cells)} | {len(last[m])} | {', '.join(best_in[m]) or '–'} "
                     f"| {', '.join(worst_in[m]) or '–'} | {', '.join(bad) or '–'} |")
    return lines


def markdown(result: BenchResult, summary: list[dict] | None = None, *, command: str = "",
             include_seconds: bool = True) -> str:
    """The summary as Markdown: settings and seeds, e3d tables, wins, seconds, skipped cells."""
    summary = summarise(result.rows) if summary is None else summary
    methods = result.methods
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    out = ["# markerfill bench", ""]
    if command:
        out += [f"Command: `{command}`  ", ""]
    out += [f"Date: {now}  "] + [f"{line}  " for line in environment_lines()] + [""]
    out += [
        f"Protocol v2 (PROTOCOL.md): test window L = {protocol.L} frames, K = {protocol.K} training windows; "
        f"{result.trials} trials per cell; base seed {result.seed}.  ",
        f"Per-trial seeds: {protocol.seed_rule()} (each row of trials.csv carries its seed).  ",
        "Errors in mm over the punched (and truly observed) samples only; e3d = mean 3-D distance, "
        "the headline; mse (Eq. 15, mm²), mae and e3d_max are in summary.csv.  ",
        "Scenarios R and T run with self training only.  "
        "\"x% unfilled\": the method left x% of the scored samples missing; its error is over the "
        "rest and it is not counted as best.",
        "",
        f"Files: {', '.join(result.files)}  ",
        f"Scenarios: {', '.join(result.scenarios)}; settings: {', '.join(result.settings)}; "
        f"methods: {', '.join(methods)}",
        "",
        "## e3d (mm) by scenario and setting, mean over files (lowest in bold)",
        "",
        *_overview(summary, methods),
        "",
        "## Where each method wins and loses (per cell, lowest / highest e3d)",
        "",
        *_wins(summary, methods),
        "",
        "## e3d (mm) per cell, mean over trials (lowest in bold)",
        "",
        *_table(summary, methods, "e3d", 2),
        "",
    ]
    out += ["## Plausibility per cell: filled samples outside the observed volume (+10 %) and jumps "
            "(> 3x the marker's largest observed step), as % of the filled samples (outside / jumps); "
            "plausible: at most 0.1 % in all", "", *_plausibility_table(summary, methods), ""]
    if include_seconds:
        out += ["## Fill time per trial (median ms)", ""]
        ms = [dict(s, ms=s["seconds"] * 1000.0) for s in summary]
        out += _table(ms, methods, "ms", 1) + [""]
    if result.skipped:
        out += ["## Skipped cells", "", "| file | scenario | setting | reason |", "|---|---|---|---|"]
        out += [f"| {k.file} | {k.scenario} | {k.setting} | {k.reason} |" for k in result.skipped]
        out += [""]
    failed = [r for r in result.rows if r.get("error")]
    if failed:
        kinds: dict[tuple, int] = {}
        for r in failed:
            kinds[(r["method"], r["error"])] = kinds.get((r["method"], r["error"]), 0) + 1
        out += ["## Failed fills", "", "| method | trials | error |", "|---|---:|---|"]
        out += [f"| {m} | {n} | {e} |" for (m, e), n in kinds.items()] + [""]
    return "\n".join(out)


def write_all(result: BenchResult, out_dir: Path, *, command: str = "") -> tuple[list[dict], str]:
    """Write trials.csv, summary.csv and summary.md into ``out_dir``; return (summary, markdown)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = summarise(result.rows)
    write_csv(result.rows, out_dir / "trials.csv", COLUMNS)
    write_csv(summary, out_dir / "summary.csv", SUMMARY_COLUMNS)
    text = markdown(result, summary, command=command)
    (out_dir / "summary.md").write_text(text + "\n")
    return summary, text
