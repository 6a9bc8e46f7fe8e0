"""``markerfill bench``: the benchmark protocol, the plots and the speed benchmark."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from ._common import UsageError, progress

HELP = "measure fill accuracy and speed on the shared trials (PROTOCOL.md)"
DESCRIPTION = (
    "Run the benchmark protocol: test windows with gaps punched per scenario, every method "
    "filling them through markerfill.fill, errors in mm over the missing samples. Writes "
    "DIR/trials.csv, DIR/summary.csv and DIR/summary.md and prints the table."
)

EPILOG = """examples:
  markerfill bench --quick
  markerfill bench --scenarios S1,M3 --settings within --methods lwpca,pchip --trials 10
  markerfill bench --quick --json | jq '.summary[] | {method, e3d}'
  markerfill bench --real-gaps --methods lwpca,pchip,pca-r2 --trials 10
  markerfill bench --quick --html
  markerfill bench --paper --trials 3
  markerfill bench --speed --quick"""


def _csv_list(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def add_arguments(parser) -> None:
    parser.add_argument("files", nargs="*", metavar="FILES",
                        help="trial files (default: every trial under --data)")
    parser.add_argument("--data", metavar="DIR",
                        help="shared trials folder (default: $MARKERFILL_DATA, else ../shared/data)")
    parser.add_argument("--scenarios", type=_csv_list, metavar="S1,M3,...",
                        help="scenarios (default: S1,M3,M6,M9,F3,F6,F9,F12,R,T; T runs only on "
                        "trials with real gaps)")
    parser.add_argument("--settings", type=_csv_list, metavar="within,cross,self",
                        help="training settings (default: all three)")
    parser.add_argument("--methods", type=_csv_list, metavar="NAME,...",
                        help="fill methods (default: every registered method; \"default\" is the method fill uses when none is given)")
    parser.add_argument("--trials", type=int, default=None, metavar="N", help="trials per cell (default 50)")
    parser.add_argument("--seed", type=int, default=0, metavar="N", help="base seed (default 0)")
    parser.add_argument("--workers", type=int, default=1, metavar="N", help="worker processes (default 1)")
    parser.add_argument("--out", default="bench-out", metavar="DIR",
                        help="output folder (default: bench-out)")
    parser.add_argument("--quick", action="store_true",
                        help="a small subset (2 files, S1/M3/F3, within+self, 3 trials, fast methods)")
    parser.add_argument("--real-gaps", action="store_true",
                        help="scenario T (real gap patterns) on the shared trials with real gaps: "
                        "gait/Eb015pr.c3d under --data and four c3d.org files under "
                        "$MARKERFILL_CONFORMANCE (default ../shared/conformance)")
    parser.add_argument("--plots", metavar="DIR", help="also draw box plots and trajectories into DIR (needs matplotlib)")
    parser.add_argument("--html", metavar="PATH", nargs="?", const=True, default=None,
                        help="also write the report as one HTML page: tables with each cell's best method, "
                             "box plots (default path: DIR/report.html)")
    parser.add_argument("--speed", action="store_true",
                        help="run the speed benchmark instead (time and memory vs gaps, markers, frames, gap length; "
                             "lwpca's linear-algebra floor; start-up)")
    parser.add_argument("--paper", action="store_true",
                        help="lay out the paper's Tables 1-4 with our figures instead (DIR/paper_tables.md; "
                             "--trials per cell, default 3; see docs/paper_tables.md)")
    parser.add_argument("--json", action="store_true",
                        help="print the summary rows (and the files written) as JSON on stdout instead of the table")


def run(args, env) -> int:
    from .. import bench
    from ..bench import report
    from ..methods import available_methods

    if args.trials is not None and args.trials < 1:
        raise UsageError("markerfill bench: --trials must be >= 1")
    if args.workers < 1:
        raise UsageError("markerfill bench: --workers must be >= 1")
    if args.plots:
        from ..bench.plots import require_matplotlib

        require_matplotlib()  # fail before the work, not after
    if isinstance(args.html, str):
        if Path(args.html).suffix.lower() not in (".html", ".htm"):
            raise UsageError(f"markerfill bench: --html {args.html}: give an .html path")
        folder = Path(args.html).parent
        if str(folder) and not folder.is_dir():
            raise UsageError(f"markerfill bench: --html {args.html}: folder {folder} does not exist")
    command = "markerfill bench " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if sys.argv[1:2] == ["bench"] else ""

    if args.speed:
        from ..bench import speed

        methods = args.methods or list(available_methods())
        rows = speed.run(methods, quick=args.quick, progress=_bar(env, "speed"))
        floor = speed.floor((1, 32) if args.quick else (8, 512)) if "lwpca" in methods else None
        text = speed.markdown(rows, floor, speed.startup(3 if args.quick else 5))
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "speed.md").write_text(text + "\n")
        if args.json:
            env.print(_json({"speed": rows, "files": [str(out / "speed.md")]}))
        else:
            env.print(text)
        return 0

    if args.paper:
        from ..bench import paper

        cells = progress(env=env, total=paper.N_CELLS, desc="paper", unit="cell")
        try:
            res = paper.run_tables(args.data, trials=args.trials or 3, tits_trials=args.trials or 3,
                                   seed=args.seed, progress=lambda _msg: cells.update(1))
        finally:
            cells.close()
        cmd = command or "markerfill bench --paper"
        path = paper.write(Path(args.out) / "paper_tables.md", res, command=cmd)
        env.print(paper.markdown(res, cmd))
        env.print(f"wrote {path}")
        return 0

    files, scenarios, settings, methods, trials = args.files or None, args.scenarios, args.settings, args.methods, args.trials
    if args.quick:
        q = bench.QUICK
        files = files or list(q["files"])
        scenarios = scenarios or list(q["scenarios"])
        settings = settings or list(q["settings"])
        methods = methods or [m for m in q["methods"] if m in available_methods()]
        trials = trials or q["trials"]
    if args.real_gaps:
        found, absent = bench.real_gap_files(args.data)
        for line in absent:
            env.stderr.write(f"markerfill bench: {line}, skipped\n")
        if not found and not files:
            raise UsageError("markerfill bench --real-gaps: none of the real-gap trials was found "
                             "(set MARKERFILL_DATA / MARKERFILL_CONFORMANCE)")
        files = files or [str(p) for p in found]
        scenarios = scenarios or ["T"]
        settings = settings or ["self"]
    trials = trials or 50

    bar = None

    def tick(done, total):
        nonlocal bar
        if bar is None:
            bar = progress(env=env, total=total, desc="bench", unit="trial")
        bar.update(done - bar.n)

    try:
        result = bench.run_benchmark(files, data=args.data, scenarios=scenarios, settings=settings,
                                     methods=methods, trials=trials, seed=args.seed, workers=args.workers,
                                     progress=tick)
    finally:
        if bar is not None:
            bar.close()
    summary, text = report.write_all(result, Path(args.out), command=command)
    files = [str(Path(args.out) / name) for name in ("trials.csv", "summary.csv", "summary.md")]
    if not args.json:
        env.print(text)
        env.print(f"wrote {Path(args.out) / 'trials.csv'}, summary.csv, summary.md")
    if args.html is not None:
        from ..bench.html import write_html

        page = write_html(result, text, Path(args.out) / "report.html" if args.html is True else Path(args.html))
        files.append(str(page))
        if not args.json:
            env.print(f"wrote {page}")
    written = []
    if args.plots:
        from ..bench import plots

        written = plots.draw_all(result, Path(args.plots), data=args.data)
        if not args.json:
            env.print("plots: " + ", ".join(str(p) for p in written))
    if args.json:
        env.print(_json({"summary": summary, "files": files, "plots": [str(p) for p in written]}))
    return 0


def _json(data) -> str:
    """JSON with NaN written as null (strict JSON has no NaN)."""
    import json
    import math

    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {str(k): clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if hasattr(v, "item") and callable(v.item):  # numpy scalars
            return clean(v.item())
        return v

    return json.dumps(clean(data), indent=2)


def _bar(env, desc):
    state = {}

    def tick(done, total):
        if "bar" not in state:
            state["bar"] = progress(env=env, total=total, desc=desc, unit="fill")
        state["bar"].update(done - state["bar"].n)
        if done >= total:
            state["bar"].close()

    return tick
