"""The study's output as text and files: the table beside the paper's numbers, the readings
table and CSV, ``simulate.json`` and each figure's series as CSV (distances and errors in R,
rates in %)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from ..errors import EvalError
from .figures import plot_figures
from .readings import MATCH, NUMBER_NAMES, PAPER_NUMBERS
from .sweep import reading_of, readings_shown


def _fmt(v):
    if v is None:
        return "-"
    if isinstance(v, float) and math.isnan(v):
        return "n/a"
    return f"{v:.4g}"


def format_table(rows) -> str:
    """The rows as a plain-text table: quantity, ours, paper."""
    w = max(len(r["quantity"]) for r in rows)
    lines = [f"{'quantity':<{w}}  {'ours':>9}  {'paper':>7}", "-" * (w + 20)]
    for r in rows:
        lines.append(f"{r['quantity']:<{w}}  {_fmt(r['ours']):>9}  {_fmt(r['paper']):>7}")
    return "\n".join(lines)


def format_readings(sweep: dict, rows=None) -> str:
    """The readings table: one row per reading (the switches that differ from the baseline;
    the default marked), one column per printed number; a cell within MATCH of the paper's
    number is marked '*'."""
    rows = readings_shown(sweep) if rows is None else rows
    labels = [reading_of(sweep, r).label() + (" [default]" if r == sweep["default"] else "")
              for r in rows]
    title = "reading (switches that differ from the baseline)"
    w = max(len(title), *map(len, labels))
    head = f"{title:<{w}}  " + "  ".join(f"{n:>12}" for n in NUMBER_NAMES) + "  within"
    paper = f"{'paper (section 5.4)':<{w}}  " + "  ".join(f"{_fmt(p):>12}" for p in PAPER_NUMBERS)
    lines = [head, paper, "-" * len(head)]
    for r, label in zip(rows, labels):
        cells = []
        for v, p in zip(sweep["values"][r], PAPER_NUMBERS):
            mark = "*" if math.isfinite(v) and abs(v / p - 1.0) <= MATCH else " "
            cells.append(f"{_fmt(float(v)) + mark:>12}")
        lines.append(f"{label:<{w}}  " + "  ".join(cells) + f"  {int(sweep['hits'][r])}/6")
    return "\n".join(lines)


def write_readings_csv(sweep: dict, path) -> str:
    """Every reading of the sweep as one CSV row: its switches and the six numbers."""
    names = list(sweep["switches"])
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([*names, *NUMBER_NAMES, "within_15_percent", "changes_from_baseline",
                    "log_distance"])
        for r in range(len(sweep["values"])):
            lv = [sweep["switches"][n][i] for n, i in zip(names, sweep["levels"][r])]
            w.writerow([*lv, *(f"{v:.6g}" for v in sweep["values"][r]), int(sweep["hits"][r]),
                        int(sweep["changes"][r]), f"{sweep['distance'][r]:.6g}"])
    return str(path)


def _json_safe(v):
    if isinstance(v, float):
        return None if not math.isfinite(v) else v
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    return v


def write_outputs(result: dict, out_dir) -> list[str]:
    """Write ``simulate.json`` and the figures into out_dir; returns the paths written."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise EvalError(f"cannot create the output folder {out}: {exc}") from None
    doc = {"rows": result["rows"], "trials": result["trials"], "seed": result["seed"],
           "setup": result["setup"], "counts": result["counts"], "curves": result["curves"]}
    path = out / "simulate.json"
    path.write_text(json.dumps(_json_safe(doc), indent=1) + "\n")
    return [str(path)] + plot_figures(result["curves"], out)


def write_series(curves: dict, out_dir) -> list[str]:
    """Each figure's series as CSV beside its PNG (same name, ``.csv``): one row per curve and
    bin, distances in R (bin edges), rates in %, errors in R, and the trials in the bin."""
    out = Path(out_dir)
    files = []

    def write(name, header, rows):
        p = out / name
        with open(p, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            w.writerows(rows)
        files.append(str(p))

    def num(v):
        return "" if v is None or not math.isfinite(v) else f"{v:.8g}"

    f5 = curves["fig5"]
    e = f5["x_edges"]
    write("fig5_lockings.csv", ["series", "camera_from_R", "camera_to_R", "lockings_percent",
                                "trials"],
          [[name, num(e[i]), num(e[i + 1]), num(s["percent"][i]), s["count"][i]]
           for name, s in f5["series"].items() for i in range(len(e) - 1)])
    for key, name, x_name, y_name in (
            ("fig6", "fig6_unlocked.csv", "previous", "camera"),
            ("fig7", "fig7_two_iterations.csv", "previous", "camera"),
            ("fig8", "fig8_locked.csv", "previous", "camera"),
            ("fig9", "fig9_exit.csv", "camera_when_locked", "moved_camera")):
        f = curves[key]
        xe, ye = f["x_edges"], f["y_edges"]
        extra = ["exit_percent"] if key == "fig9" else []
        rows = []
        for who in ("paper", "default tracker"):
            g = f[who]
            for iy in range(len(ye) - 1):
                for ix in range(len(xe) - 1):
                    row = [who, num(xe[ix]), num(xe[ix + 1]), num(ye[iy]), num(ye[iy + 1]),
                           num(g["mean"][iy][ix]), g["count"][iy][ix]]
                    if extra:
                        row.append(num(g["exit_percent"][iy]))
                    rows.append(row)
        write(name, ["method", f"{x_name}_from_R", f"{x_name}_to_R", f"{y_name}_from_R",
                     f"{y_name}_to_R", "mean_error_R", "trials", *extra], rows)
    g = curves["grunert"]
    e = g["x_edges"]
    write("grunert_locking.csv", ["method", "camera_from_R", "camera_to_R", "mean_error_R",
                                  "trials"],
          [[name, num(e[i]), num(e[i + 1]), num(g[name]["mean"][i]), g[name]["count"][i]]
           for name in ("Grunert", "Grunert with locking") for i in range(len(e) - 1)])
    return files
