"""A sweep's results: one row per world (the measured quantities and each claim's verdict), the CSV table, the
maps of which claims hold where, and the report (sensitivity.md).

Everything here reads the files a sweep wrote (each point's calibration.json, its experiments' claims.csv and
the random group's events), so a report can be rebuilt from a finished or half-finished sweep.
"""
from __future__ import annotations

import csv
import json
import math
import statistics
from pathlib import Path

from tools.analysis.legs import legs
from tools.experiments.allocation import best_static
from tools.experiments.sweep_spec import Point, SweepSpec

CLAIMS = ("6.1-a", "6.1-b", "6.1-c", "6.1-d", "6.2-a", "6.2-b", "6.2-drop", "6.2-rise", "6.2-random", "6.2-static",
          "6.3-a", "6.3-drop", "6.3-random", "6.3-vs-6.2", "6.3-periods", "6.4-a", "6.4-b", "6.4-c", "6.4-drop",
          "6.4-back")
UNSUPPORTED = ("6.4-a", "6.4-c")   # these fail on the paper's own tables (docs/reproduction.md)
SUPPORTED = tuple(c for c in CLAIMS if c not in UNSUPPORTED)
REPRODUCED = "reproduced"


def point_row(spec: SweepSpec, point: Point, point_dir: Path) -> dict:
    """The row of one world: its changes, the calibration's quantities, and each claim's verdict and p."""
    row: dict = {"point": point.name, **{path: point.changes.get(path, "") for path in spec.axes}}
    calibration = _json(point_dir / "calibration.json")
    if calibration is not None:
        row.update(calibration_columns(calibration))
    row.update(leg_columns(point_dir / "experiments" / "initial" / "random", spec.scenario(point)))
    row.update(experiment_columns(_json(point_dir / "experiments" / "aggregate.json")))
    claims = _claims(point_dir / "experiments" / "claims.csv")
    if claims:
        for claim in CLAIMS:
            verdict, p = claims.get(claim, ("", None))
            row[f"{claim} verdict"], row[f"{claim} p"] = verdict, p
        row["claims reproduced"] = sum(claims.get(c, ("",))[0] == REPRODUCED for c in CLAIMS)
        row["supported claims reproduced"] = sum(claims.get(c, ("",))[0] == REPRODUCED for c in SUPPORTED)
        row["supported claims judged"] = sum(bool(claims.get(c, ("",))[0]) for c in SUPPORTED)
        judged = row["supported claims judged"]
        if judged:
            row["share of judged claims reproduced"] = row["supported claims reproduced"] / judged
    return row


def _json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def calibration_columns(calibration: dict) -> dict:
    """c, i and s per circuit and robot count, the margins of Eqs. 3 and 4, the interference checks, the ratios
    that decide 6.2-static, the seconds an avoidance costs, and the best static allocations of 6 and 5 robots."""
    c = {int(n): {int(m): v for m, v in row.items()} for n, row in calibration["completion_per_min"].items()}
    i = {int(n): {int(m): v for m, v in row.items()} for n, row in calibration["interference_per_traversal"].items()}
    s = {int(n): {int(m): v for m, v in row.items()} for n, row in calibration["slot_value"].items()}
    out: dict = {}
    for name, table in (("c", c), ("i", i), ("s", s)):
        for n in sorted(table):
            for m in range(1, 6):
                out[f"{name}({n},{m})"] = table[n].get(m)
    values = calibration.get("values", [17.0, 14.0])
    high = 1 + max(range(len(values)), key=lambda k: values[k])
    low = next(n for n in sorted(c) if n != high)
    out["eq3 margin"] = _margin(lambda: min(s[y][3] for y in s) - max(s[x][4] for x in s))
    out["eq4 margin"] = _margin(lambda: s[high][3] - max(s[x][3] for x in s if x != high))
    verdicts = calibration.get("verdicts", {})
    out["eq3"] = verdicts.get("eq3", {}).get("pass")
    out["eq4"] = verdicts.get("eq4", {}).get("pass")
    out["i checks"] = all(v.get("pass") for k, v in verdicts.items() if k.startswith("i("))
    out["c3/c2"] = _margin(lambda: (c[1][3] + c[2][3]) / (c[1][2] + c[2][2]))
    out["c4/c3"] = _margin(lambda: (c[1][4] + c[2][4]) / (c[1][3] + c[2][3]))
    out["s per avoidance (3 robots)"] = _margin(lambda: statistics.fmean(
        (3 / (2 * c[n][3]) - 1 / (2 * c[n][1])) * 60.0 / i[n][3] for n in (high, low)))
    # 6.2's comparison with full allocations: learners in 3:2 against the static 2:3 group
    out["3:2 - 2:3 /min"] = _margin(lambda: (10 * c[high][3] + c[low][2]) - (10 * c[high][2] + c[low][3]))
    for robots in (6, 5):
        best = best_static(c, robots, high, low)
        out[f"best static {robots}"], out[f"best static {robots} /min"] = best["best"], best["performance"]
    out.update(margin_columns(calibration))
    return out


def margin_columns(calibration: dict) -> dict:
    """With --margins: each allocation's best decision margin per circuit (tools/experiments/margins.py) and how
    many of the four allocations move or stay as the claims need."""
    margins = calibration.get("decision_margins")
    if margins is None:
        return {}
    out: dict = {f"margin {key} {name}": row[name]["best"] for key, row in margins.items() for name in ("high", "low")}
    checks = [v for k, v in calibration.get("verdicts", {}).items() if k.startswith("margins ")]
    out["margins as needed"] = sum(bool(v.get("pass")) for v in checks)
    return out


def experiment_columns(aggregate: dict | None) -> dict:
    """What the learners did: 6.1's time in 3:3 and 4:2, 6.2's in 3:2 and 2:3 (stable period, % of time), and
    6.2's stable performance of the learners against the static group (weighted deliveries / min)."""
    experiments = (aggregate or {}).get("experiments", {})
    out: dict = {}
    for name, states in (("initial", ("3:3", "4:2")), ("vacancy", ("3:2", "2:3"))):
        table = experiments.get(name, {}).get("states", {})
        for state in states:
            if state in table.get("states", []) and "A" in table:
                out[f"{state} % ({name})"] = table["A"]["mean"][table["states"].index(state)]
    performance = experiments.get("vacancy", {}).get("performance", {})
    learners, static = (performance.get(g, {}).get("stable", {}).get("mean") for g in ("A", "S"))
    if learners is not None and static is not None:
        out["6.2 learners /min"], out["6.2 static /min"] = learners, static
        out["6.2 learners - static /min"] = learners - static
    return out


def _margin(compute) -> float | None:
    try:
        value = compute()
    except (KeyError, TypeError, ZeroDivisionError, ValueError):
        return None
    return value if math.isfinite(value) else None


def leg_columns(random_dir: Path, scenario) -> dict:
    """What a change of circuit costs: the random group's mean change leg over its mean own leg (stable period)."""
    from tools.experiments.trials import load_events, load_result

    own, change = [], []
    for trial in sorted(random_dir.glob("trial-*")):
        result = load_result(trial)
        if result is None:
            continue
        report = legs(load_events(trial), [], scenario, start_s=float(result["spec"]["stable_start"]))
        circuit = {b.id: b.circuit for b in scenario.beacons}
        for (a, b), times in report.times.items():
            (own if circuit[a] == circuit[b] else change).extend(times)
    if not own or not change:
        return {}
    return {"own leg s": statistics.fmean(own), "change leg s": statistics.fmean(change),
            "change / own": statistics.fmean(change) / statistics.fmean(own)}


def _claims(path: Path) -> dict[str, tuple[str, float | None]]:
    """claim -> (the claim's verdict, its binding p: the largest part's p, or the smallest for a 'same' claim)."""
    try:
        rows = list(csv.DictReader(path.open()))
    except OSError:
        return {}
    out: dict[str, tuple[str, float | None]] = {}
    for claim in dict.fromkeys(r["claim"] for r in rows):
        parts = [r for r in rows if r["claim"] == claim]
        ps = [float(r["p"]) for r in parts if r.get("p") not in ("", None)]
        same = parts[0].get("expect") == "same"
        out[claim] = (parts[0]["claim verdict"], (min(ps) if same else max(ps)) if ps else None)
    return out


def write_csv(path: Path, rows: list[dict]) -> None:
    columns = list(dict.fromkeys(k for r in rows for k in r))
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)


# ---------------------------------------------------------------- figures
QUANTITIES = (("share of judged claims reproduced", "share of the judged claims (of the 18) reproduced"),
              ("c3/c2", "c(n,3) / c(n,2): what a third robot adds"),
              ("c4/c3", "c(n,4) / c(n,3): what a fourth robot adds"),
              ("3:2 - 2:3 /min", "static 3:2 minus static 2:3 (weighted deliveries / min)"),
              ("eq3 margin", "Eq. 3 margin: min s(y,3) - max s(x,4)"),
              ("change / own", "a change of circuit's leg over an own leg (random group)"),
              ("i(1,3)", "i(1,3): avoidances per traversal, 3 robots"),
              ("i(1,4)", "i(1,4): avoidances per traversal, 4 robots"),
              ("3:3 % (initial)", "6.1: learners' time in 3:3 (%)"),
              ("4:2 % (initial)", "6.1: learners' time in 4:2 (%)"),
              ("3:2 % (vacancy)", "6.2: learners' time in 3:2 (%)"),
              ("6.2 learners - static /min", "6.2: learners minus static 2:3 (weighted deliveries / min)"))


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def figure_claims(path: Path, rows: list[dict]) -> None:
    """Which claims hold in which world: a cell per point and claim, green where it reproduces, with its p."""
    plt = _plt()
    done = [r for r in rows if "claims reproduced" in r]
    fig, ax = plt.subplots(figsize=(1.0 + 0.55 * len(CLAIMS), 1.2 + 0.32 * max(1, len(done))))
    for y, row in enumerate(done):
        for x, claim in enumerate(CLAIMS):
            verdict, p = row.get(f"{claim} verdict"), row.get(f"{claim} p")
            colour = "#59a14f" if verdict == REPRODUCED else "#e15759" if verdict else "#bab0ac"
            ax.add_patch(plt.Rectangle((x, y), 0.95, 0.9, color=colour, alpha=0.55 if claim in UNSUPPORTED else 0.9))
            if p is not None:
                ax.text(x + 0.47, y + 0.45, f"{p:.2g}", ha="center", va="center", fontsize=6)
    ax.set_xlim(0, len(CLAIMS))
    ax.set_ylim(0, max(1, len(done)))
    ax.set_xticks([x + 0.47 for x in range(len(CLAIMS))], CLAIMS, rotation=70, fontsize=7)
    ax.set_yticks([y + 0.45 for y in range(len(done))],
                  [f"{r['point']}  ({r['supported claims reproduced']}/18)" for r in done], fontsize=7)
    ax.invert_yaxis()
    ax.set_title("claims per world: green reproduced, red not (p in the cell); 6.4-a and 6.4-c, pale, fail on the "
                 "paper's own tables", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def figure_maps(path: Path, rows: list[dict], axes: list[str]) -> bool:
    """Heatmaps over the first two axes (lines over one axis) of the quantities that separate the worlds."""
    plt = _plt()
    numeric = [a for a in axes if all(isinstance(r.get(a), (int, float)) for r in rows if r.get(a) != "")]
    if not numeric:
        return False
    shown = [(k, t) for k, t in QUANTITIES if any(isinstance(r.get(k), (int, float)) for r in rows)]
    if not shown:   # nothing measured yet (a sweep's first report)
        return False
    cols = 4
    fig, grid = plt.subplots((len(shown) + cols - 1) // cols, cols, figsize=(4.2 * cols, 3.4 * ((len(shown) + 3) // 4)),
                             squeeze=False)
    for ax, (key, title) in zip(grid.flat, shown):
        if len(numeric) >= 2:
            _heatmap(ax, rows, numeric[0], numeric[1], key)
        else:
            _line(ax, rows, numeric[0], key)
        ax.set_title(title, fontsize=8)
    for ax in list(grid.flat)[len(shown):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def _heatmap(ax, rows: list[dict], x_axis: str, y_axis: str, key: str) -> None:
    xs = sorted({r[x_axis] for r in rows if isinstance(r.get(x_axis), (int, float))})
    ys = sorted({r[y_axis] for r in rows if isinstance(r.get(y_axis), (int, float))})
    cells: dict = {}
    for r in rows:
        if isinstance(r.get(key), (int, float)) and r.get(x_axis) in xs and r.get(y_axis) in ys:
            cells.setdefault((xs.index(r[x_axis]), ys.index(r[y_axis])), []).append(float(r[key]))
    import numpy as np
    image = np.full((len(ys), len(xs)), np.nan)
    for (i, j), values in cells.items():
        image[j, i] = statistics.fmean(values)
    shown = ax.imshow(image, origin="lower", aspect="auto", cmap="viridis")
    for (i, j), values in cells.items():
        ax.text(i, j, f"{statistics.fmean(values):.3g}", ha="center", va="center", fontsize=7, color="white")
    ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=7)
    ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys], fontsize=7)
    ax.set_xlabel(x_axis, fontsize=7)
    ax.set_ylabel(y_axis, fontsize=7)
    ax.figure.colorbar(shown, ax=ax, shrink=0.8)


def _line(ax, rows: list[dict], x_axis: str, key: str) -> None:
    points = sorted((r[x_axis], r[key]) for r in rows if isinstance(r.get(key), (int, float))
                    and isinstance(r.get(x_axis), (int, float)))
    ax.plot([p[0] for p in points], [p[1] for p in points], "o-")
    ax.set_xlabel(x_axis, fontsize=7)
    ax.grid(alpha=0.3)


# ---------------------------------------------------------------- the report
SUMMARY_COLUMNS = ("c(1,2)", "c(1,3)", "c(1,4)", "c3/c2", "c4/c3", "i(1,3)", "i(1,4)", "eq3 margin", "eq4 margin",
                   "change / own", "3:2 - 2:3 /min", "best static 6", "best static 5", "3:3 % (initial)",
                   "4:2 % (initial)", "3:2 % (vacancy)", "2:3 % (vacancy)", "6.2 learners - static /min")


def _cell(value) -> str:
    if value is None or value == "":
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def markdown(spec: SweepSpec, rows: list[dict], command: str, figures: dict[str, str]) -> str:
    """sensitivity.md: what was searched and how, the table of worlds, and the maps."""
    lines = [f"# Sensitivity: {spec.name}", "",
             f"**Command:** `{command}`", "",
             f"{len(spec.points)} worlds, each the base world "
             f"({spec.base_path or 'the paper’s defaults'}) with the changes of its row. In each: `vchain "
             f"calibrate` ({spec.calibration.repeats} repeat(s) of every static allocation m:6-m, "
             f"{spec.calibration.sim_hours:g} simulated h each) and the experiments {', '.join(spec.experiments)} "
             f"with {spec.trials} trials per group at {spec.time_scale:g} of the paper's durations, seed "
             f"{spec.seed}. The verdicts use the paper's 90% level. The numbers behind this page are in "
             "`sweep.csv`, one row per world, and each world's files under `points/`.", ""]
    if "claims" in figures:
        lines += [f"![claims per world]({figures['claims']})", ""]
    if "maps" in figures:
        lines += [f"![the quantities that separate the worlds]({figures['maps']})", ""]
    axes = spec.axes
    header = ["point", *axes, "claims reproduced / judged", *SUMMARY_COLUMNS]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        judged = row.get("supported claims judged")
        claims = f"{row['supported claims reproduced']} / {judged}" if judged else ""
        cells = [row["point"], *(_cell(row.get(a)) for a in axes), claims,
                 *(_cell(row.get(k)) for k in SUMMARY_COLUMNS)]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["",
              "Columns: claims: of the 18 claims the paper's tables support, those reproduced and those the "
              "experiments run could judge; c(n,m) deliveries per minute with m robots on circuit n (static, 6 "
              "robots); c3/c2 and c4/c3 pool both circuits; i(n,m) avoidances per traversal; Eq. 3 margin min "
              "s(y,3) − max s(x,4) and Eq. 4 margin s(h,3) − s(l,3) with s = r − p·i (Eq. 2); change / own: the "
              "random group's mean leg that changes circuit over its mean own leg (what exploring costs); 3:2 − "
              "2:3: what the third high-value robot is worth against the static 2:3 group of 6.2, in weighted "
              "deliveries per minute (10 high, 1 low); best static: the allocation of 6 and 5 robots with the most "
              "weighted deliveries from c(n,m); 3:3 % ... 2:3 %: the learning group's time in that state in the stable "
              "period of 6.1 or 6.2; learners − static: 6.2's stable performance of the learning group minus the "
              "static group's.", ""]
    lines += _verdict_table(rows)
    return "\n".join(lines) + "\n"


def _verdict_table(rows: list[dict]) -> list[str]:
    done = [r for r in rows if "claims reproduced" in r]
    if not done:
        return []
    lines = ["## Each claim in each world (R reproduced, - not; p)", "",
             "| point | " + " | ".join(CLAIMS) + " |", "|" + "---|" * (len(CLAIMS) + 1)]
    for row in done:
        cells = []
        for claim in CLAIMS:
            verdict, p = row.get(f"{claim} verdict"), row.get(f"{claim} p")
            mark = "R" if verdict == REPRODUCED else "-" if verdict else ""
            cells.append(f"{mark} {p:.2g}" if isinstance(p, float) else mark)
        lines.append(f"| {row['point']} | " + " | ".join(cells) + " |")
    return lines + [""]


def write_report(out: Path, spec: SweepSpec, rows: list[dict], command: str) -> Path:
    """sweep.csv, figures/ and sensitivity.md in the sweep's directory; returns the report's path."""
    write_csv(out / "sweep.csv", rows)
    (out / "figures").mkdir(exist_ok=True)
    figures = {}
    if any("claims reproduced" in r for r in rows):
        figure_claims(out / "figures" / "claims.png", rows)
        figures["claims"] = "figures/claims.png"
    if figure_maps(out / "figures" / "maps.png", rows, spec.axes):
        figures["maps"] = "figures/maps.png"
    path = out / "sensitivity.md"
    path.write_text(markdown(spec, rows, command, figures))
    return path
