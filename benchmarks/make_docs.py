"""Regenerate docs/benchmarks.md (and docs/img/*.png) from the benchmark command.

Usage, from the project root::

    python benchmarks/make_docs.py [bench options...]      # e.g. --trials 50 --workers 2
    python benchmarks/make_docs.py --no-speed --trials 10  # skip the speed sweeps
    python benchmarks/make_docs.py --reuse                 # re-assemble from bench-out/ only

Runs ``markerfill bench <options> --out bench-out --plots docs/img`` and
``markerfill bench --speed``, then writes docs/benchmarks.md with the exact commands, the
machine, the date, the protocol's decisions, and every table the runs printed.
"""

from __future__ import annotations

import io
import shlex
import sys
import time
from pathlib import Path

from markerfill.cli import Environment, program

ROOT = Path(__file__).resolve().parents[1]

DECISIONS = """\
## How the benchmark is run (decisions on top of PROTOCOL.md)

- **Data.** Every trial under `$MARKERFILL_DATA` (default `../shared/data`); unlabelled points
  (HDM05 `*0 *1 *2`) dropped; positions converted to mm (tennis is stored in metres).
- **Seeds.** Each trial of each (file, scenario, setting) cell has its own seed
  `SeedSequence([base_seed, crc32("<file>|<scenario>|<setting>|<index>")])`; the seed is in every
  row of `trials.csv` and `markerfill.bench.rebuild_case` rebuilds the exact trial from it.
  Two runs with the same base seed give identical error figures (tested, serial and `--workers`).
- **Windows.** `within`: five disjoint 400-frame windows of the trial, one (at random) is the test
  window, the other four train; trials under 2 000 frames (CMU 85_02, tennis, gait) are skipped.
  `cross`: four windows from the other trials of the same data folder and marker set (CMU trains
  CMU, HDM05 trains HDM05); tennis and gait have no partner and are skipped. `self`: no training.
- **No leak.** The method gets the gappy test window (punched entries NaN) and training windows
  sharing no frame with it; `source` is cleared so nothing can re-read the file.
- **Scenario R.** Whole trial, `self` only; 8 gaps on 8 distinct markers, lengths
  round(exp(U(log 10, log 600))) capped at frames − 1; each gap touches the first or last frame
  with probability 0.1 (even odds which), else its start is uniform among positions touching
  neither edge.
- **Scenario T (PROTOCOL.md v2, real gap patterns).** Whole trial, `self` only, on trials with
  real gaps: the trial's own missing mask shifted by a random offset in [F/4, 3F/4] frames
  (wrapping round), punched where observed; scored on the punched samples. Every row also carries
  the plausibility counts `filled`, `outside` and `jumps` (see [real_gaps.md](real_gaps.md));
  `markerfill bench --real-gaps` runs T on the five shared trials with real gaps.
- **Real gaps (gait/Eb015pr.c3d, 450 frames, 1.9 % missing).** It enters in the `self` setting
  only (too short for `within`, no partner for `cross`): gaps are punched as the scenario says,
  its real gaps stay missing (methods fill them too), and errors are measured over the samples
  that were punched *and* truly observed. Punched markers are drawn among the markers fully
  observed in the window when there are enough of them.
- **Methods** run through `markerfill.fill` with their default edge policy; methods that do not
  learn get no training windows. Samples a method leaves missing are counted (`unfilled`),
  shown as "x% unfilled" in the tables and exclude the method from "best" in that cell; a method
  that raises is recorded per trial (`error` column, "failed").
- **Which methods.** Every registered method but `auto` (`--methods` lists them): `auto`
  validates every gap's candidates on the trial, 5-10x lwpca's time per trial, which would
  make this run hours long; its cells and the default method's (`--methods default`: lwpca, or
  auto on a short heavily gapped trial) on scenario T are in docs/selection.md and the README.
  The speed section covers the methods issue 15 measures (lwpca, pca-r2, pchip).
"""

USAGE = """\
## Using it to tune a method

```python
from markerfill import bench
from markerfill.methods.pca_r2 import PCAR2

# held-out seeds: tune on --seed 1, report on the default --seed 0
result = bench.run_benchmark(["cmu/135_02.c3d", "hdm05/HDM_bd_05-01_01_120.c3d"],
                             scenarios="M3,M9", settings="within,cross", trials=10, seed=1,
                             methods={"default": "pca-r2", "wide": PCAR2(width=400.0)})
for row in bench.summarise(result.rows):
    print(row["file"], row["scenario"], row["setting"], row["method"], round(row["e3d"], 1))
```

`markerfill bench --quick` (2 files, S1/M3/F3, within + self, 3 trials, the fast methods) takes
seconds; `bench.rebuild_case(result, row)` gives the exact gappy window, truth and training
windows of any row.
"""


FAITHFULNESS = """\
How to read it: the port's gap draws are its own and cannot be reproduced here, so only
differences well beyond the standard errors mean something.  "flat weights" is what a port that
read the tennis file's metres without converting would compute (width 200 m, every weight ~1);
"no origin" skips the moving coordinate system of step 1; "+ duplicates" keeps the HDM05
unlabelled copies of LFHD, CLAV and LFWT as predictors.
"""


def _faithfulness(out: Path, trials: int, reuse: bool) -> list[str]:
    """pca-r2 in scenario R beside the public port's figures (benchmarks/pca_r2_faithfulness.py)."""
    path = out / "faithfulness.md"
    if not reuse:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import pca_r2_faithfulness

        path.write_text(pca_r2_faithfulness.markdown(pca_r2_faithfulness.measure(trials)) + "\n")
    if not path.exists():
        return []
    return ["## pca-r2 against the public port of PCA_R2 (scenario R)", "", path.read_text().strip(), "",
            FAITHFULNESS]


def _time_split(out: Path) -> list[str]:
    """Summed fill time per setting from trials.csv: what the 15-minute target depends on."""
    import csv

    total: dict[str, float] = {}
    n = 0
    for r in csv.DictReader(open(out / "trials.csv")):
        key = "R (self)" if r["scenario"] == "R" else r["setting"]
        if r["seconds"] != "nan":
            total[key] = total.get(key, 0.0) + float(r["seconds"])
        n += 1
    s = sum(total.values())
    parts = ", ".join(f"{k} {v:.0f} s ({100 * v / s:.0f} %)" for k, v in total.items())
    return [f"Fill time summed over the {n} fills of the run above: {parts}; the wall time of the "
            "command is given at the top (it includes loading, gap punching and scoring).", ""]


def _bench_plots(img: Path) -> list[Path]:
    """The plots ``markerfill bench --plots`` draws (box plots, trajectories): the only files of
    docs/img this script replaces (the view's screenshots and fill plots there are kept)."""
    return sorted([*img.glob("box_*.png"), *img.glob("trajectory_*.png")])


def _run(argv: list[str]) -> str:
    env = Environment(stdout=io.StringIO(), stderr=sys.stderr)
    status = program(argv, env)
    if status != 0:
        raise SystemExit(f"markerfill {' '.join(argv)} failed with status {status}")
    return env.stdout.getvalue()


def _strip_title(text: str) -> str:
    lines = text.strip().splitlines()
    return "\n".join(lines[1:]).strip() if lines and lines[0].startswith("# ") else text.strip()


def main(argv: list[str]) -> int:
    if "-h" in argv or "--help" in argv:  # (before anything is deleted or run)
        print(__doc__.strip())
        return 0
    speed = "--no-speed" not in argv
    reuse = "--reuse" in argv
    args = [a for a in argv if a not in ("--no-speed", "--reuse")]
    img = ROOT / "docs" / "img"
    img.mkdir(parents=True, exist_ok=True)
    out = ROOT / "bench-out"
    bench_argv = ["bench", *args, "--out", str(out), "--plots", str(img)]
    cmd = "markerfill " + " ".join(shlex.quote(a) for a in bench_argv[:-4] + ["--out", "bench-out", "--plots", "docs/img"])
    if reuse:
        lines = (out / "commands.txt").read_text().splitlines()
        from markerfill.bench import plots
        from markerfill.bench.runner import load_result

        for old in _bench_plots(img):
            old.unlink()
        plots.draw_all(load_result(out), img)
    else:
        for old in _bench_plots(img):
            old.unlink()
        t0 = time.perf_counter()
        _run(bench_argv)
        lines = [f"    {cmd}      # {time.perf_counter() - t0:.0f} s wall"]
        if speed:
            t0 = time.perf_counter()
            (out / "speed.md").unlink(missing_ok=True)
            _run(["bench", "--speed", "--out", str(out)])
            lines.append(f"    markerfill bench --speed --out bench-out      # {time.perf_counter() - t0:.0f} s wall")
        (out / "commands.txt").write_text("\n".join(lines) + "\n")
    summary = (out / "summary.md").read_text()
    speed_file = out / "speed.md"
    speed_text = speed_file.read_text() if speed_file.exists() else ""
    speed = bool(speed_text)
    pngs = sorted(p.name for p in _bench_plots(img))
    parts = [
        "# Benchmarks",
        "",
        "Generated by `python benchmarks/make_docs.py`, which ran",
        "",
        *lines,
    ]
    parts += [
        "",
        "Regenerate it whenever a method changes. Timings depend on the machine and its load "
        "(the machine and date are stated below).",
        "",
        DECISIONS,
        USAGE,
        "## Accuracy",
        "",
        _strip_title(summary).replace("## ", "### "),
        "",
        *_time_split(out),
        *_faithfulness(out, 20, reuse),
        "## Plots",
        "",
    ]
    parts += [f"![{p}](img/{p})" for p in pngs] + [""]
    if speed:
        parts += ["## Speed", "", _strip_title(speed_text).replace("## ", "### "), ""]
    (ROOT / "docs").mkdir(exist_ok=True)
    (ROOT / "docs" / "benchmarks.md").write_text("\n".join(parts) + "\n")
    print(f"wrote {ROOT / 'docs' / 'benchmarks.md'} ({len(pngs)} plots)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
