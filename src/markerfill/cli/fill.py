"""``markerfill fill IN -o OUT``: fill the gaps of one trial and write the result.

The input file is never overwritten unless ``--in-place`` is given.  Output paths are checked
before any work starts, and saving is atomic, so an error leaves no partial output behind.
"""

from __future__ import annotations

import argparse
import json
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from ._load import add_read_arguments
from ._common import Environment, ExitStatus, InputError, UsageError

HELP = "fill the gaps of a trial and write the filled trial"
DESCRIPTION = (
    "Fill the missing markers of IN with a method (see 'markerfill methods') and write OUT. "
    "Only missing samples are written; observed samples are kept bit for bit. Frames are the "
    "unit of --max-gap. The default method is lwpca (auto on a short trial with 25 % or more missing), else pchip."
)

EPILOG = """examples:
  markerfill fill walk.c3d -o walk_filled.c3d
  markerfill fill walk.c3d -o walk_filled.c3d --train calib.c3d run.c3d --max-gap 240
  markerfill fill walk.trc -o walk_filled.trc --method pchip --markers LKNE,RKNE --edge hold
  markerfill fill walk.c3d -o walk_filled.c3d --json | jq .gaps_filled
  markerfill fill walk.c3d -o walk_filled.c3d --report -      # JSON report on stdout"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="IN", help="trial to fill (.c3d, .trc, .csv, .npz, QTM .tsv)")
    parser.add_argument("-o", "--output", metavar="OUT", help="where to write the filled trial")
    parser.add_argument("--method", metavar="NAME", help="fill method (default: lwpca, or auto on a short trial with 25 %% or more "
                        "missing; pchip if lwpca is not available)")
    parser.add_argument("--max-gap", metavar="FRAMES", type=int,
                        help="longest gap to fill, in frames; longer gaps stay missing (default: no limit)")
    parser.add_argument("--train", metavar="FILE", nargs="+", action="extend", default=[],
                        help="training trials for methods that learn (matched by marker label)")
    parser.add_argument("--edge", choices=("leave", "hold", "extrapolate"),
                        help="gaps touching the first or last frame: leave missing, hold the nearest "
                             "observed sample, or let the method extrapolate (default: the method's own)")
    parser.add_argument("--markers", metavar="LABEL,...",
                        help="fill only these markers (comma-separated labels; default: all labelled markers)")
    parser.add_argument("--option", metavar="KEY=VALUE", action="append", default=[],
                        help="a method parameter (repeatable); values are read as int, float, "
                             "true/false, none, else text")
    parser.add_argument("--constraints", metavar="NAME,...", default="",
                        help="post-processing of the fill: continuity (ramp away the jumps at the gap edges), "
                             "segments (keep distances to rigid neighbours in their observed range); "
                             "default none (docs/plausibility.md)")
    parser.add_argument("--in-place", action="store_true", help="overwrite IN with the filled trial")
    parser.add_argument("--report", metavar="PATH", nargs="?", const=True, default=None,
                        help="write a JSON report (default path: OUT with suffix .fill.json; '-' = stdout, "
                             "the summary then goes to stderr)")
    parser.add_argument("--json", action="store_true",
                        help="print the result (the report) as JSON on stdout instead of the summary")
    parser.add_argument("--confidence", metavar="PATH",
                        help="write the method's estimated error of every filled sample as CSV "
                             "(frame, marker, expected_error_mm); methods that estimate none write only the header")
    parser.add_argument("--plot", metavar="PATH",
                        help="draw the markers with the most filled frames (observed, filled, "
                             "± estimated error, gaps shaded) to PATH (.png, .svg, .pdf; needs matplotlib)")
    parser.add_argument("--html", metavar="PATH",
                        help="write one self-contained HTML page of the fill: gap timeline, 3D player, "
                             "trajectories with the estimated error (see docs/view.md)")
    parser.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    add_read_arguments(parser)


def parse_value(text: str):
    """A typed value from the command line: int, float, bool, None, else the text itself."""
    low = text.strip().lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if low in ("none", "null"):
        return None
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_options(items: list[str]) -> dict:
    """``["k=v", ...]`` -> ``{"k": typed v}``; a malformed item is a usage error."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or not key.isidentifier():
            raise UsageError(f"--option expects KEY=VALUE, got {item!r}")
        out[key] = parse_value(value)
    return out


def default_method() -> str:
    """``lwpca`` when it is registered, else ``pchip``."""
    from ..methods import method_names

    return "lwpca" if "lwpca" in method_names() else "pchip"  # names only: nothing imported


def make_method(name: str, options: dict):
    """The method instance; unknown names or parameters and bad values are usage errors."""
    from ..methods import get_method

    try:
        return get_method(name, **options)
    except (ValueError, TypeError) as exc:
        raise UsageError(str(exc)) from None


def check_output_path(path: Path, what: str = "output") -> None:
    """Fail before any work if ``path`` cannot be written (unknown format, missing folder)."""
    from ..io._registry import format_for

    format_for(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{path}: {what} folder {folder} does not exist")
    if path.is_dir():
        raise InputError(f"{path}: {what} is a folder")


def _same_file(a: Path, b: Path) -> bool:
    """True if ``a`` and ``b`` name one file: same resolved path, or same device and inode
    (symbolic and hard links)."""
    try:
        if a.resolve() == b.resolve():
            return True
        sa, sb = os.stat(a), os.stat(b)
        return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)
    except OSError:
        return False


def refuse_inputs(option: str, path: Path, inputs: dict[str, list[Path]]) -> None:
    """A usage error if ``path`` (given with ``option``) names one of ``inputs`` ({what: paths})."""
    for what, paths in inputs.items():
        for x in paths:
            if _same_file(path, x):
                hint = ": use --in-place to overwrite it" if what == "the input file" and option == "-o" else \
                    ": give another path"
                raise UsageError(f"{option} {path} is {what} {x}{hint}" if Path(x) != path else
                                 f"{option} {path} is {what}{hint}")


def check_method_name(name: str) -> None:
    """Refuse an unknown method name as :func:`make_method` would, without importing the
    method's module when the name is known (read from the modules' source)."""
    from ..methods import method_names

    if name not in method_names():
        make_method(name, {})  # imports them all and says which names exist


@dataclass
class _NothingToFill:
    """The report of a trial without gaps, made without the fill machinery (start-up)."""

    notes: list[str] = field(default_factory=list)


def run(args: argparse.Namespace, env: Environment) -> int:
    from ..gaps import find_gaps
    from ..io import save

    src = Path(args.input)
    if args.in_place:
        if args.output and Path(args.output).resolve() != src.resolve():
            raise UsageError("give either --in-place or -o OUT, not both")
        out = src
    else:
        if not args.output:
            raise UsageError("an output path is needed: -o OUT (or --in-place to overwrite IN)")
        out = Path(args.output)
    inputs = {"the input file": [src], "a --train file": [Path(p) for p in args.train]}
    if not args.in_place:
        refuse_inputs("-o", out, inputs)
    if args.max_gap is not None and args.max_gap < 1:
        raise UsageError(f"--max-gap must be a whole number of frames >= 1, got {args.max_gap}")
    # the method is made (its module imported) before any work when options or training trials
    # need checking, else only once the trial has gaps: a bad name is refused before any work either way
    # no --method: lwpca, or auto on a short heavily gapped trial (markerfill.filling.default_method),
    # chosen once the trial is read; with --option the options are lwpca's
    method_options = parse_options(args.option)
    method_name = args.method or (default_method() if method_options else None)
    method = make_method(method_name, method_options) if method_name and (method_options or args.train) else None
    if method is None and method_name:
        check_method_name(method_name)
    markers = None
    if args.markers is not None:
        markers = [m.strip() for m in args.markers.split(",") if m.strip()]
        if not markers:
            raise UsageError("--markers needs at least one label")
    report_path = None
    to_stdout = args.json or args.report == "-"
    if args.report is not None and args.report != "-":
        report_path = out.with_suffix(".fill.json") if args.report is True else Path(args.report)
    check_output_path(out)
    conf_path = Path(args.confidence) if args.confidence else None
    plot_path = Path(args.plot) if args.plot else None
    if plot_path is not None:
        if plot_path.suffix.lower() not in (".png", ".svg", ".pdf"):
            raise UsageError(f"--plot {plot_path}: give a .png, .svg or .pdf path")
        from ..plotting import require_matplotlib

        try:
            require_matplotlib()
        except ImportError as exc:
            raise InputError(str(exc)) from None
    html_path = Path(args.html) if args.html else None
    if html_path is not None and html_path.suffix.lower() not in (".html", ".htm"):
        raise UsageError(f"--html {html_path}: give an .html path")
    for what, path in (("report", report_path), ("confidence", conf_path), ("plot", plot_path), ("html", html_path)):
        if path is None:
            continue
        refuse_inputs(f"--{what}", path, {**inputs, "the output file": [out]})
        folder = path.parent if str(path.parent) else Path(".")
        if not folder.is_dir():
            raise InputError(f"{path}: {what} folder {folder} does not exist")

    from ._load import load_trial, read_options, reading_notes

    constraints = [c.strip() for c in args.constraints.split(",") if c.strip()]
    if constraints:
        from ..constraints import CONSTRAINTS

        unknown = [c for c in constraints if c not in CONSTRAINTS]
        if unknown:
            raise UsageError(f"--constraints: unknown {', '.join(unknown)} (known: {', '.join(CONSTRAINTS)})")
    options = read_options(args)
    trial = load_trial(src, options, env, quiet=args.quiet)
    training = [load_trial(p, options, env, strict=False, quiet=args.quiet) for p in args.train]
    gaps = find_gaps(trial)
    # no gap and nothing but the output asked for: no method, no fill; a C3D output is then the
    # input's bytes, checked byte for byte (markerfill.save's unchanged=True)
    nothing = (len(gaps) == 0 and method is None and markers is None and not to_stdout
               and all(p is None for p in (report_path, conf_path, plot_path, html_path)))
    chose = None
    if method is None and not nothing:
        if method_name is None:
            from ..filling import default_method as default_for, default_note

            method_name = default_for(trial)
            chose = default_note(method_name)
        method = make_method(method_name, method_options)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if nothing:
            filled, report = trial, _NothingToFill()
            save(trial, out, unchanged=True)
        else:
            from ..filling import fill

            filled, report = fill(trial, method, training, max_gap=args.max_gap, edge=args.edge,
                                  markers=markers, constraints=constraints)
            if chose:
                report.notes.insert(0, chose)
            save(filled, out, unchanged=report.frames_filled == 0)  # what the writer warns about becomes a note too
    for w in caught:
        if str(w.message) not in report.notes:
            report.notes.append(str(w.message))
    report.notes[:0] = reading_notes(trial)

    edge = args.edge or (method.default_edge if method is not None else None)
    if report_path is not None or to_stdout:
        data = {
            "input": str(src),
            "output": str(out),
            "edge": edge,
            "max_gap": args.max_gap,
            "markers": markers,
            "training": [str(p) for p in args.train],
            **report.as_dict(),
        }
        if report_path is not None:
            _write_json(data, report_path)
        if to_stdout:
            env.print(json.dumps(data, indent=2))
    if conf_path is not None:
        _write_confidence(report, trial, conf_path)
    if plot_path is not None:
        from ..plotting import fill_plot

        fill_plot(trial, filled, report, plot_path)
    if html_path is not None:
        from ..view import write_report

        write_report(html_path, trial, filled, report, names=(str(src), str(out)))

    if not args.quiet and not args.json:
        # with --report - stdout carries the JSON alone: the summary goes to stderr
        shown = Environment(stdout=env.stderr, stderr=env.stderr) if to_stdout else env
        _print_summary(shown, src, out, trial, gaps, report, method, edge, args.max_gap, report_path, conf_path,
                       plot_path, markers, html_path)
    return ExitStatus.OK


def _write_json(data: dict, path: Path) -> None:
    from ..io._registry import atomic_write_text

    atomic_write_text(path, json.dumps(data, indent=2) + "\n")


def _write_confidence(report, trial, path: Path) -> None:
    """One row per filled sample with an estimate: frame number, marker label, mm."""
    import numpy as np

    lines = ["frame,marker,expected_error_mm"]
    if report.confidence is not None:
        rows, cols = np.nonzero(np.isfinite(report.confidence))
        order = np.lexsort((rows, cols))  # marker by marker, frames in order
        names = trial.labels
        lines += [f"{trial.first_frame + r},{names[c]},{report.confidence[r, c]:.2f}"
                  for r, c in zip(rows[order], cols[order])]
    from ..io._registry import atomic_write_text

    atomic_write_text(path, "\n".join(lines) + "\n")


def _print_left(p, report, first_frame: int, most: int = 20) -> None:
    """One line per gap piece the acceptance step left or re-solved (the first ``most``)."""
    lines = []
    for o in report.outcomes:
        for piece in o.pieces:
            if piece.reason and piece.reason != "the method could not fill it":
                what = f"filled by {piece.model}" if piece.model else "left"
                lines.append(f"  {o.gap.label} frames {piece.first + first_frame}-{piece.last + first_frame}: "
                             f"{what} ({piece.reason})")
        for flag in o.flags:
            lines.append(f"  {o.gap.label} frames {o.gap.first + first_frame}-{o.gap.last + first_frame}: flagged, {flag}")
    if lines:
        p(f"plausibility: {len(lines)} gap pieces re-solved, left or flagged:")
        for line in lines[:most]:
            p(line)
        if len(lines) > most:
            p(f"  ... and {len(lines) - most} more (--report for all)")


def _print_summary(env, src, out, trial, gaps, report, method, edge, max_gap, report_path, conf_path=None,
                   plot_path=None, markers=None, html_path=None) -> None:
    p = env.print
    p(f"{src}: {trial.n_frames} frames x {trial.n_markers} markers at {trial.rate:g} Hz ({trial.unit})")
    if len(gaps) == 0:
        p("no gaps found: nothing to fill")
    else:
        limit = f", max gap {max_gap} frames" if max_gap else ""
        p(f"method {method.name} (edge {edge}{limit})")
        partial = report.n_gaps - report.n_filled - report.n_left
        extra = f", {partial} partly filled" if partial else ""
        p(f"gaps: {report.n_gaps} found, {report.n_filled} filled, {report.n_left} left{extra}; "
          f"{report.frames_filled} frames filled in {report.seconds:.2f} s")
        rows = report.per_marker()
        if markers is not None:  # --markers: the chosen markers' rows only
            chosen = {trial.labels[trial.index(m)] for m in markers if _has(trial, m)}
            rows = {k: v for k, v in rows.items() if k in chosen}
            mine = [o for o in report.outcomes if o.gap.label in chosen]
            p(f"chosen markers ({', '.join(markers)}): {len(mine)} gaps, "
              f"{sum(o.status == 'filled' for o in mine)} filled; the other markers' gaps are left")
        width = max([6, *(len(k) for k in rows)])
        est = any("expected_error_mm" in r for r in rows.values())
        head = f"  {'marker':<{width}}  {'gaps':>4}  {'filled':>6}  {'frames filled':>13}  {'frames left':>11}"
        p(head + ("  est. error mm" if est else "") + "  filled by")
        by: dict[str, list[str]] = {}
        for o in report.outcomes:
            names = by.setdefault(o.gap.label, [])
            names += [n for n in (o.filled_by or "").split(", ") if n and n not in names]
        for label, r in rows.items():
            line = f"  {label:<{width}}  {r['gaps']:>4}  {r['filled_gaps']:>6}  {r['filled_frames']:>13}  {r['left_frames']:>11}"
            if est:
                e = r.get("expected_error_mm")
                line += f"  {e:>13.1f}" if e is not None else f"  {'-':>13}"
            p(line + (f"  {', '.join(by.get(label, []))}" if by.get(label) else ""))
        _print_left(p, report, trial.first_frame)
    for note in report.notes:
        p(f"note: {note}")
    p(f"wrote {out}" + ("" if len(gaps) else " (a copy of the input)"))
    if report_path is not None:
        p(f"wrote report {report_path}")
    if conf_path is not None:
        p(f"wrote confidence {conf_path}")
    if plot_path is not None:
        p(f"wrote plot {plot_path}" + ("" if len(gaps) else " (the trial: it has no gaps)"))
    if html_path is not None:
        p(f"wrote page {html_path}")


def _has(trial, label: str) -> bool:
    try:
        trial.index(label)
        return True
    except KeyError:
        return False
