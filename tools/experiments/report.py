"""Files people read: per-experiment CSVs, the aggregate JSON and CSV, the figures and report.md.

`build(out)` reads every finished trial under OUT (see tools/experiments/experiments.py for the layout) and
rewrites all of them, so the report always covers every experiment present.
"""
from __future__ import annotations

import csv
import json
import math
import os
from datetime import datetime, UTC
from pathlib import Path

import numpy as np

from tools.experiments import distraction, stats
from tools.experiments.allocation import (best_static, circuit_segments, completion_table, count_on, lasting_moves,
                                          load_calibration, merge_tables, table_to_json)
from tools.analysis.states import shares_by_window
from tools.experiments.trials import ERROR_FILE, load_events, load_result

ORDER = ("initial", "vacancy", "no-vacancy", "swap", "distraction", "calibrate")
SECTIONS = {"initial": "6.1", "vacancy": "6.2", "no-vacancy": "6.3", "swap": "6.4", "distraction": "ext.",
            "calibrate": "-"}
TITLES = {"initial": "Initial task distribution", "vacancy": "Vacancy from robot breakdown",
          "no-vacancy": "Breakdown without vacancy", "swap": "Changing sub-task values",
          "distraction": "Distractions: robots that leave and come back", "calibrate": "Calibration of c(n, m)"}
SOURCES = {"vacancy": "initial", "no-vacancy": "initial", "swap": "vacancy", "distraction": "initial"}
GROUP_NAMES = {"vc": "learning (VC, A)", "random": "random (R)", "static": "static (S)"}
COLORS = {"vc": "#1f5fa8", "random": "#d08a1e", "static": "#3b8e3b"}


# ---------------------------------------------------------------- loading
def load_all(out: Path) -> tuple[dict, dict, dict]:
    """data: experiment -> group -> results (by trial); errors: experiment -> [dir]; meta: experiment -> json."""
    data: dict[str, dict[str, list[dict]]] = {}
    errors: dict[str, list[str]] = {}
    meta: dict[str, dict] = {}
    for exp in ORDER:
        exp_dir = out / exp
        if not exp_dir.is_dir():
            continue
        if (exp_dir / "experiment.json").is_file():
            meta[exp] = json.loads((exp_dir / "experiment.json").read_text())
        for group_dir in sorted(p for p in exp_dir.iterdir() if p.is_dir()):
            results = []
            for tdir in sorted(group_dir.glob("trial-*")):
                result = load_result(tdir)
                if result is not None:
                    results.append(result)
                elif (tdir / ERROR_FILE).is_file():
                    errors.setdefault(exp, []).append(str(tdir))
            if results:
                results.sort(key=lambda r: r["spec"]["trial"])
                data.setdefault(exp, {})[group_dir.name] = results
        if exp in data:
            rank = {"vc": 0, "random": 1, "static": 2}
            data[exp] = dict(sorted(data[exp].items(), key=lambda kv: (rank.get(kv[0], 3), kv[0])))
    return data, errors, meta


def phase_meta(out: Path) -> dict:
    """experiment.json of the phases of experiments beyond the paper (OUT/<experiment>/<phase>/), by "exp/phase"."""
    return {f"{p.parent.parent.name}/{p.parent.name}": json.loads(p.read_text())
            for p in sorted(out.glob("*/*/experiment.json")) if p.parent.parent.name not in ORDER}


def completion(out: Path, data: dict) -> tuple[dict, str, dict]:
    """c(n, m): the calibration file if present, else the static trials' stable periods completed by random's."""
    path = out / "calibration.json"
    if path.is_file():
        try:
            record = json.loads(path.read_text())
            return load_calibration(path), f"calibration file {path.name} ({record.get('source', '')})", {}
        except ValueError:
            pass
    static = [r["occupancy_stable"] for g in data.values() for name, rs in g.items() if name.startswith("static")
              for r in rs]
    random = [r["occupancy_stable"] for g in data.values() for name, rs in g.items() if name == "random"
              for r in rs]
    table, origin = merge_tables(completion_table(static), completion_table(random, min_deliveries=20))
    return table, ("estimated from the stable periods of the static trials, completed from the random trials "
                   "(robots on a circuit = robots whose last target was on it)"), origin


# ---------------------------------------------------------------- per experiment
def timeline(results: list[dict], scale: float) -> list[dict]:
    """Per learning trial: dedication at start and end, and the lasting moves onto the high-value circuit."""
    rows = []
    window = max(120.0, 1800.0 * scale)
    for r in results:
        whole, spec, high = r["whole"], r["spec"], int(r["high_circuit"])
        ids = list(spec["robot_ids"])
        last = {rid: r["dedicated"][rid]["last_circuit"] for rid in ids}
        segs = circuit_segments(whole["moves"], ids, last, whole["duration_s"])
        moves = lasting_moves(segs, window, whole["duration_s"])
        onto_high = [m for m in moves if m["to"] == high]
        start = {rid: r["dedicated"][rid]["greedy_circuit_at_start"] for rid in ids}
        end = {rid: r["dedicated"][rid]["greedy_circuit"] for rid in ids}
        rows.append({
            "trial": spec["trial"], "removed": spec.get("removed"), "high": high,
            "dedicated_high_start": sum(1 for v in start.values() if v == high),
            "dedicated_high_end": sum(1 for v in end.values() if v == high),
            "to_high": [rid for rid in ids if start[rid] not in (None, high) and end[rid] == high],
            "to_low": [rid for rid in ids if start[rid] == high and end[rid] not in (None, high)],
            "first_lasting_onto_high": onto_high[0] if onto_high else None,
            "lasting_moves": moves, "window_s": window})
    return rows


def filling(out: Path, exp: str, results: list[dict], rows: list[dict], scale: float) -> dict:
    """How the learners' time in the state the paper predicts after the disruption (h:l with h = half the robots,
    rounded up) grows, hour by hour of the trial (an hour at the trial's time scale), averaged over the trials
    whose vacancy was filled, stayed open, or never opened (the timeline's dedication counts)."""
    robots = len(results[0]["spec"]["robot_ids"])
    h = (robots + 1) // 2
    bin_s = 3600.0 * scale
    bins = max(1, math.ceil(results[0]["whole"]["duration_s"] / bin_s - 1e-9))
    kinds: dict[str, list] = {}
    for result, row in zip(results, rows, strict=True):
        kind = ("no vacancy" if row["dedicated_high_start"] >= h else
                "filled" if row["dedicated_high_end"] > row["dedicated_high_start"] else "open")
        events = load_events(out / exp / "vc" / f"trial-{result['spec']['trial']:03d}")
        kinds.setdefault(kind, []).append(shares_by_window(events, f"{h}:{robots - h}", bin_s, bins))
    return {"state": f"{h}:{robots - h}", "bin_s": bin_s, "bins": bins,
            "kinds": {k: {"n": len(v), "mean": [_mean_of(column) for column in zip(*v)]} for k, v in kinds.items()}}


def _mean_of(values) -> float | None:
    known = [v for v in values if v is not None]
    return sum(known) / len(known) if known else None


def policy_counts(results: list[dict]) -> dict:
    """Greedy policies ('source circuit->sink circuit') of the learning robots at the start and end of the trials."""
    out = {}
    for when, key in (("start", "greedy_policy_at_start"), ("end", "greedy_policy")):
        counts: dict[str, int] = {}
        for r in results:
            for d in r["dedicated"].values():
                if d.get(key):
                    counts[d[key]] = counts.get(d[key], 0) + 1
        out[when] = dict(sorted(counts.items()))
    out["robots"] = sum(len(r["dedicated"]) for r in results)
    return out


def mean_series(results: list[dict], key: str = "whole") -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    series = [r[key]["performance_series"] for r in results if r[key]["performance_series"]]
    if not series:
        return None
    n = min(len(s) for s in series)
    t = np.array([p[0] for p in series[0][:n]])
    y = np.array([[p[1] for p in s[:n]] for s in series])
    return t, y.mean(axis=0), (y.std(axis=0, ddof=1) if len(series) > 1 else np.zeros(n))


def experiment_aggregate(exp: str, data: dict, c: dict, meta: dict, alpha: float) -> dict:
    groups = data[exp]
    anchor = groups.get("vc") or next(iter(groups.values()))
    robots = stats.robots_of(anchor[0])
    values = anchor[0]["values"]
    high = int(anchor[0]["high_circuit"])
    low = 2 if high == 1 else 1
    agg = {"experiment": exp, "section": SECTIONS[exp], "robots": robots, "values": values, "high_circuit": high,
           "trials": {g: len(rs) for g, rs in groups.items()}}
    if exp == "calibrate":
        return agg
    agg["states"] = stats.state_table(groups, robots)
    agg["performance"] = stats.performance_table(groups)
    best = best_static(c, robots, high, low)
    agg["best_static"] = best
    a_mean = agg["performance"].get("A", {}).get("stable", {}).get("mean")
    agg["A_percent_of_best_static"] = (100.0 * a_mean / best["performance"]
                                       if a_mean is not None and best["performance"] else None)
    if "static" in groups:
        circuits = groups["static"][0]["spec"]["circuits"]
        h = sum(1 for x in circuits if x == high)
        predicted = next((r["performance"] for r in best["candidates"] if r["h"] == h), None)
        agg["static_allocation"] = f"{h}:{robots - h}"
        agg["static_predicted"] = predicted
    agg["claims"] = stats.claims_for(exp, data, alpha)
    if exp in SOURCES and "vc" in groups:
        agg["timeline"] = timeline(groups["vc"], meta.get("time_scale", 1.0))
    if "vc" in groups:
        agg["policies"] = policy_counts(groups["vc"])
    return agg


# ---------------------------------------------------------------- CSV and JSON
def write_trials_csv(path: Path, exp: str, groups: dict) -> None:
    rows = []
    for group, results in groups.items():
        for r in results:
            spec, robots = r["spec"], stats.robots_of(r)
            high = int(r["high_circuit"])
            row = {"experiment": exp, "group": group, "trial": spec["trial"], "seed": spec["seed"],
                   "robots": robots, "robot_ids": " ".join(spec["robot_ids"]), "removed": spec.get("removed") or "",
                   "values": " ".join(f"{v:g}" for v in r["values"]), "controller": spec["controller"]}
            for s, v in stats.shares(r).items():
                row[f"state {s} %"] = round(v, 3)
            row["unassigned s (stable)"] = round(r["stable"]["state_seconds"].get("unassigned", 0.0), 1)
            row["performance stable /min"] = round(r["stable"]["performance_per_min"], 4)
            row["performance convergence /min"] = round(r["convergence"]["performance_per_min"], 4)
            row["performance early /min"] = round(r["windows"].get("early", {}).get("performance_per_min", 0.0), 4)
            dels = r["stable"]["deliveries"]
            row["deliveries high (stable)"] = dels.get(str(high), 0)
            row["deliveries low (stable)"] = sum(v for k, v in dels.items() if int(k) != high)
            row["deliveries whole trial"] = sum(r["whole"]["deliveries"].values())
            row["avoidances"] = sum(r["avoidances"].values())
            row["dedicated to high at end"] = sum(1 for d in r["dedicated"].values() if d["greedy_circuit"] == high)
            rows.append(row)
    _write_csv(path, rows)


def _write_csv(path: Path, rows: list[dict]) -> None:
    fields: list[str] = []
    for row in rows:
        fields += [k for k in row if k not in fields]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def aggregate_rows(aggregates: dict) -> list[dict]:
    rows = []
    for exp, agg in aggregates.items():
        table = agg.get("states")
        if table:
            for label in ("A", "R", "S"):
                if label in table:
                    for s, m, sd in zip(table["states"], table[label]["mean"], table[label]["sd"]):
                        rows.append({"experiment": exp, "group": label, "quantity": f"state {s} %", "mean": m,
                                     "sd": sd, "n": table[label]["n"]})
            for s, t in zip(table["states"], table["T"]):
                rows.append({"experiment": exp, "group": "T", "quantity": f"state {s} %", "mean": t, "sd": "",
                             "n": ""})
        for label, perf in agg.get("performance", {}).items():
            for window in ("stable", "convergence", "early"):
                d = perf[window]
                rows.append({"experiment": exp, "group": label, "quantity": f"performance {window} /min",
                             "mean": d["mean"], "sd": d["sd"], "n": d["n"]})
        best = agg.get("best_static")
        if best and best["best"]:
            rows.append({"experiment": exp, "group": f"best static {best['best']}", "quantity":
                         "performance /min (predicted from c(n,m))", "mean": best["performance"], "sd": "", "n": ""})
    return rows


def claim_rows(aggregates: dict) -> list[dict]:
    rows = []
    for agg in aggregates.values():
        for c in agg.get("claims", []):
            for part in c.get("parts", [c]):
                rows.append({"claim": c["id"], "part": part["id"] if "parts" in c else "", "section": c["section"],
                             "expect": part.get("expect", ""), "test": part.get("test", ""),
                             "a": part.get("a", {}).get("label", ""), "mean a": part.get("a", {}).get("mean"),
                             "sd a": part.get("a", {}).get("sd"), "n a": part.get("a", {}).get("n"),
                             "b": part.get("b", {}).get("label", ""), "mean b": part.get("b", {}).get("mean"),
                             "sd b": part.get("b", {}).get("sd"), "n b": part.get("b", {}).get("n"),
                             "statistic": part.get("statistic"), "p": part.get("p"),
                             "verdict": part["verdict"], "claim verdict": c["verdict"],
                             "paper tables p": part.get("paper_check", {}).get("p"),
                             "paper tables verdict": part.get("paper_check", {}).get("verdict", "")})
    return rows


# ---------------------------------------------------------------- figures
def _plt():
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def figure_states(path: Path, exp: str, agg: dict, scale: float) -> None:
    plt = _plt()
    table = agg["states"]
    names = table["states"]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(8.0, 4.6))
    present = [(label, g) for label, g in (("A", "vc"), ("R", "random")) if label in table]
    width = 0.8 / max(1, len(present))
    for k, (label, group) in enumerate(present):
        row = table[label]
        means = [m or 0.0 for m in row["mean"]]
        sds = [s or 0.0 for s in row["sd"]]
        ax.bar(x + (k - (len(present) - 1) / 2) * width, means, width, yerr=sds, capsize=3,
               color=COLORS[group], alpha=0.85, label=f"{GROUP_NAMES[group]}, mean ± sd (n={row['n']})")
    ax.scatter(x, table["T"], marker="_", s=600, linewidths=2.2, color="black", zorder=5,
               label="T: Equation 5 (binomial)")
    paper = stats.PAPER_TABLES.get(exp)
    if paper and len(paper["A"]["mean"]) == len(names):
        ax.scatter(x - (width / 2 if len(present) > 1 else 0), paper["A"]["mean"], marker="o", s=40,
                   facecolors="none", edgecolors="#0b2b55", linewidths=1.5, zorder=6,
                   label=f"paper's A ({paper['table']})")
    if paper and "R" in paper and len(paper["R"]["mean"]) == len(names):
        ax.scatter(x + width / 2, paper["R"]["mean"], marker="s", s=34, facecolors="none",
                   edgecolors="#7a4a00", linewidths=1.5, zorder=6, label=f"paper's R ({paper['table']})")
    ax.set_xticks(x, names)
    ax.set_xlabel("state h:l  (h robots whose last target was on the high-value circuit)")
    ax.set_ylabel("time in state [% of stable period]")
    ax.set_ylim(0, max(60.0, ax.get_ylim()[1]))
    ax.set_title(f"{SECTIONS[exp]} {TITLES[exp]}: time distribution, stable period\n"
                 f"{agg['robots']} robots, values {'/'.join(f'{v:g}' for v in agg['values'])}, "
                 f"time scale {scale:g}")
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def figure_performance(path: Path, exp: str, data: dict, agg: dict, meta: dict) -> None:
    plt = _plt()
    groups = data[exp]
    fig, ax = plt.subplots(figsize=(11.0, 4.8))
    styles = {"vc": dict(lw=2.6, ls="-"), "random": dict(lw=1.6, ls="--"), "static": dict(lw=1.1, ls="-")}
    source = SOURCES.get(exp)
    if source and "vc" in data.get(source, {}):
        prev = mean_series(data[source]["vc"])
        if prev is not None:
            t, m, _ = prev
            keep = t >= t[-1] - min(3600.0 * meta.get("time_scale", 1.0) * 1.0, t[-1] * 0.4)
            ax.plot((t[keep] - t[-1]) / 3600.0, m[keep], color="#777777", lw=2.0,
                    label=f"before: {source} A ({SECTIONS[source]}), end of trial")
            ax.axvline(0.0, color="black", lw=0.8)
            ax.annotate("robot removed" if exp != "swap" else "values swapped", (0.0, 0.98),
                        xycoords=("data", "axes fraction"), xytext=(4, 0), textcoords="offset points",
                        ha="left", va="top", fontsize=8)
    for group in ("vc", "random", "static"):
        if group not in groups:
            continue
        s = mean_series(groups[group])
        if s is None:
            continue
        t, m, sd = s
        label = GROUP_NAMES[group] + (f" {agg.get('static_allocation')}" if group == "static" else "")
        ax.plot(t / 3600.0, m, color=COLORS[group], label=f"{label} (n={len(groups[group])})", **styles[group])
        ax.fill_between(t / 3600.0, m - sd, m + sd, color=COLORS[group], alpha=0.12, lw=0)
    best = agg.get("best_static")
    if best and best["best"]:
        ax.axhline(best["performance"], color="#a00000", ls=":", lw=1.6,
                   label=f"best static {best['best']} (from c(n, m))")
    stable_h = meta.get("durations", {}).get("stable_start")
    if stable_h:
        ax.axvline(stable_h / 3600.0, color="#444444", ls="-.", lw=0.9)
        ax.annotate(" stable period →", (stable_h / 3600.0, 0.02), xycoords=("data", "axes fraction"),
                    fontsize=8, color="#444444")
    ax.set_xlabel("simulated time [h]")
    ax.set_ylabel("performance [weighted deliveries / min]\n(10 per high-value, 1 per low-value delivery)")
    bin_min = meta.get("durations", {}).get("bin_s", 300.0) / 60.0
    ax.set_title(f"{SECTIONS[exp]} {TITLES[exp]}: group performance, mean ± sd over trials "
                 f"({bin_min:g}-min bins)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def figure_timeline(path: Path, exp: str, result: dict, row: dict, meta: dict) -> None:
    plt = _plt()
    whole, spec, high = result["whole"], result["spec"], int(result["high_circuit"])
    ids = list(spec["robot_ids"])
    last = {rid: result["dedicated"][rid]["last_circuit"] for rid in ids}
    segs = circuit_segments(whole["moves"], ids, last, whole["duration_s"])
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10.5, 5.4), sharex=True,
                                      gridspec_kw={"height_ratios": [3, 1.3]})
    colors = {high: "#c0392b", (2 if high == 1 else 1): "#2e6fba"}
    for k, rid in enumerate(ids):
        for circuit in sorted({s[2] for s in segs[rid]}):
            spans = [(t0 / 3600.0, (t1 - t0) / 3600.0) for t0, t1, c in segs[rid] if c == circuit]
            top.broken_barh(spans, (k - 0.38, 0.76), color=colors.get(circuit, "grey"), lw=0)
        start = result["dedicated"][rid].get("greedy_policy_at_start") or "?"
        end = result["dedicated"][rid].get("greedy_policy") or "?"
        top.annotate(f" {start.replace('->', '→')} ⇒ {end.replace('->', '→')}",
                     (1.0, k), xycoords=("axes fraction", "data"), va="center", fontsize=8)
    for move in row["lasting_moves"]:
        top.plot(move["t"] / 3600.0, ids.index(move["robot"]), marker="v" if move["to"] == high else "^",
                 color="black", ms=6)
    top.set_yticks(range(len(ids)), ids)
    top.set_ylabel("robot")
    from matplotlib.patches import Patch
    from matplotlib.lines import Line2D
    top.legend(handles=[Patch(color=colors[high], label=f"last target on high-value circuit {high}"),
                        Patch(color=colors[2 if high == 1 else 1], label="last target on low-value circuit"),
                        Line2D([], [], marker="v", color="black", ls="", label="lasting move onto high"),
                        Line2D([], [], marker="^", color="black", ls="", label="onto low (≥75% of the next "
                               f"{row['window_s'] / 60:.0f} min there)")],
               fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.02), ncol=4, frameon=False)
    steps = count_on(segs, high, whole["duration_s"])
    bottom.step([t / 3600.0 for t, _ in steps], [n for _, n in steps], where="post", color=colors[high], lw=1.0)
    bottom.set_ylabel("robots on\nhigh circuit")
    bottom.set_yticks(range(len(ids) + 1))
    bottom.set_xlabel("simulated time [h]")
    stable = meta.get("durations", {}).get("stable_start")
    for a in (top, bottom):
        if stable:
            a.axvline(stable / 3600.0, color="#444444", ls="-.", lw=0.9)
        a.grid(axis="x", alpha=0.3)
    removed = f", {spec.get('removed')} removed at start" if spec.get("removed") else ", values swapped at start"
    top.set_title(f"{SECTIONS[exp]} {TITLES[exp]}: each robot's circuit over time, trial {spec['trial']}"
                  f"{removed}\n(right: greedy policy, source circuit→sink circuit, at start ⇒ at end; "
                  f"dash-dot: stable period starts)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------- report.md
def _f(x, digits: int = 1) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "–"
    return f"{x:.{digits}f}"


def _p(p) -> str:
    if p is None:
        return "–"
    return f"{p:.3g}" if p >= 0.001 else f"{p:.1e}"


def _ms(d: dict, digits: int = 1) -> str:
    if not d or d.get("mean") is None:
        return "–"
    if d.get("n") is None:
        return _f(d["mean"], digits)
    return f"{_f(d['mean'], digits)} ± {_f(d.get('sd'), digits)} (n={d['n']})"


def _claim_lines(c: dict) -> list[str]:
    lines = []
    parts = c.get("parts")
    check = c.get("paper_check", {}).get("verdict", "n/a")
    if parts is None:
        if "note" in c and "a" not in c:
            return [f"| {c['id']} | {c['paper']} | – | – | – | – | **inconclusive** ({c['note']}) | – |"]
        pc = c.get("paper_check")
        pc_text = f"{pc['verdict']} (p={_p(pc['p'])})" if pc else "n/a"
        return [f"| {c['id']} | {c['paper']} | {c['a']['label']}: {_ms(c['a'], 2)}; {c['b']['label']}: "
                f"{_ms(c['b'], 2)} | {c['test']} | {_f(c['statistic'], 2)} | {_p(c['p'])} | **{c['verdict']}** | "
                f"{pc_text} |"]
    lines.append(f"| {c['id']} | {c['paper']} | (rule: {c['rule']}) | | | | **{c['verdict']}** | {check} |")
    for part in parts:
        pc = part.get("paper_check")
        pc_text = f"{pc['verdict']} (p={_p(pc['p'])})" if pc else "n/a"
        lines.append(f"| ↳ {part['id']} | {part['paper']} | {part['a']['label']}: {_ms(part['a'], 2)}; "
                     f"{part['b']['label']}: {_ms(part['b'], 2)} | {part['test']} | {_f(part['statistic'], 2)} | "
                     f"{_p(part['p'])} | {part['verdict']} | {pc_text} |")
    return lines


def _state_table_md(exp: str, agg: dict) -> list[str]:
    table = agg["states"]
    paper = stats.PAPER_TABLES.get(exp, {})
    lines = ["| state | paper A μ ± σ | ours A μ ± σ | paper R μ ± σ | ours R μ ± σ | T (Eq. 5) |",
             "|---|---|---|---|---|---|"]
    for h, s in enumerate(table["states"]):
        def cell(src, label, h=h):
            if label not in src:
                return "–"
            return f"{_f(src[label]['mean'][h])} ± {_f(src[label]['sd'][h])}"
        lines.append(f"| {s} | {cell(paper, 'A')} | {cell(table, 'A')} | {cell(paper, 'R')} | "
                     f"{cell(table, 'R')} | {_f(table['T'][h])} |")
    n = ", ".join(f"{k} {table[k]['n']}" for k in ("A", "R") if k in table)
    lines.append("")
    lines.append(f"Paper: n = 20 trials per row ({paper.get('table', 'no table')}; the paper's values, as "
                 f"reported). Ours: n = {n}. Percent of the stable period's assigned time (a state exists once "
                 f"every robot has reached a target).")
    return lines


def build(out: Path, alpha: float = stats.ALPHA) -> Path:
    out = Path(out)
    data, errors, meta = load_all(out)
    c, c_source, c_origin = completion(out, data)
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    aggregates = {}
    for exp in ORDER:
        if exp not in data:
            continue
        m = meta.get(exp, {})
        agg = experiment_aggregate(exp, data, c, m, m.get("alpha", alpha))
        if exp == "distraction":   # its own analysis and claims (tools/experiments/distraction.py)
            agg["distraction"] = distraction.aggregate(out, data[exp], m.get("time_scale", 1.0), m.get("alpha", alpha))
            agg["claims"] = agg["distraction"]["claims"]
        aggregates[exp] = agg
        write_trials_csv(out / exp / "trials.csv", exp, data[exp])
        if exp == "calibrate":
            continue
        scale = m.get("time_scale", 1.0)
        figure_states(figures / f"{exp}-states.png", exp, agg, scale)
        figure_performance(figures / f"{exp}-performance.png", exp, data, agg, m)
        if agg.get("timeline"):
            agg["filling"] = filling(out, exp, data[exp]["vc"], agg["timeline"], scale)
            figure_timeline(figures / f"{exp}-timeline.png", exp, data[exp]["vc"][0], agg["timeline"][0], m)
    record = {"generated": datetime.now(UTC).isoformat(timespec="seconds"),
              "completion_per_min": table_to_json(c), "completion_source": c_source, "completion_origin": c_origin,
              "experiments": aggregates, "paper_self_check": stats.paper_self_check(),
              "errors": errors, "meta": meta}
    (out / "aggregate.json").write_text(json.dumps(record, indent=1, default=_json_default))
    _write_csv(out / "aggregate.csv", aggregate_rows(aggregates))
    _write_csv(out / "claims.csv", claim_rows(aggregates))
    path = out / "report.md"
    runs = {**meta, **phase_meta(out)}
    body = render(out, aggregates, runs, errors, c, c_source, c_origin) if aggregates else header(runs, errors)
    path.write_text(body + extra_sections(out))
    return path


def extra_sections(out: Path) -> str:
    """The sections that experiments beyond the paper wrote as OUT/<experiment>/section.md, in name order."""
    return "".join("\n" + p.read_text() for p in sorted(out.glob("*/section.md")))


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    return str(o)


def _filling_lines(fill: dict | None) -> list[str]:
    if not fill:
        return []
    span = "hour" if fill["bin_s"] == 3600.0 else f"{_f(fill['bin_s'] / 60, 1)} simulated min"
    L = [f"Time in {fill['state']} by {span} of the trial (% of the time every robot had a target; mean over the "
         f"trials of each kind):", "",
         "| trials | n | " + " | ".join(str(k + 1) for k in range(fill["bins"])) + " |",
         "|---|---|" + "---|" * fill["bins"]]
    for kind in ("filled", "open", "no vacancy"):
        row = fill["kinds"].get(kind)
        if row:
            L.append(f"| {kind} | {row['n']} | " + " | ".join(_f(v, 0) for v in row["mean"]) + " |")
    return L + [""]


def header(meta: dict, errors: dict) -> str:
    """The report of a run without the paper's experiments: its title, how it was run and on what code."""
    return "\n".join(title_lines(meta) + run_lines(meta, errors)) + "\n"


def machine(meta: dict) -> dict:
    """The machine the first phase ran on, as its experiment.json notes it."""
    return next(iter(meta.values()), {}).get("machine", {})


def title_lines(meta: dict) -> list[str]:
    """The report's title, when and where it was made, and a warning at a reduced time scale."""
    mach = machine(meta)
    L = ["# Reproduction report: Multi-Robot Task-Allocation through Vacancy Chains",
         "",
         "Dahl, Matarić and Sukhatme. This project's numbers next to the paper's. **Values labelled \"paper\" are "
         "copied from the paper's Tables 1-4**; everything else was measured here.",
         "",
         f"Generated {datetime.now(UTC).isoformat(timespec='seconds')} on {mach.get('platform', '?')}, "
         f"{mach.get('cpus', '?')} CPUs, Python {mach.get('python', '?')}.",
         ""]
    scales = {m.get("time_scale", 1.0) for m in meta.values()}
    if any(s != 1.0 for s in scales):
        L += [f"> **Time scale {', '.join(f'{s:g}' for s in sorted(scales))}**: every duration and convergence "
              "period is scaled down from the paper's. The paper's claims concern 5-7.5 h trials; at a small scale "
              "the learners have little time to converge and the verdicts below say little about the paper.", ""]
    return L


def verdict_lines(aggregates: dict) -> list[str]:
    """Every claim's verdict, one line each, and how the tests were made."""
    L = ["## Verdicts at a glance", "",
          "| claim | section | our verdict | on the paper's own tables |", "|---|---|---|---|"]
    for agg in aggregates.values():
        for cl in agg.get("claims", []):
            check = cl.get("paper_check", {}).get("verdict", "n/a")
            L.append(f"| {cl['id']} | {cl['section']} | {cl['verdict']} | {check} |")
    L += ["", "Tests: two-sided, alpha = 0.10 (the paper's 90% level). Welch's t-test between independent groups; "
          "paired t-test within the same trials (two states or two periods of one trial, or a trial and the "
          "trial whose Q-tables it started from); one-sample t-test against T. \"On the paper's own tables\" "
          "applies Welch's test to the paper's reported means and sds with n = 20 (n/a where the paper gives no "
          "numbers).", ""]
    return L


def run_lines(meta: dict, errors: dict) -> list[str]:
    """Each phase's command, trials, durations and wall time; the machine, the code and any failed trials."""
    mach = machine(meta)
    L = ["## How it was run", "", "| experiment | command | seed | trials | transport | time scale | duration | "
          "convergence | wall time | failed |", "|---|---|---|---|---|---|---|---|---|---|"]
    for exp, m in meta.items():
        d = m.get("durations", {})
        L.append(f"| {exp} | `{m.get('command', '?')}` | {m.get('seed')} | {m.get('trials')} | "
                 f"{m.get('transport')} | {m.get('time_scale', 1.0):g} | {_f(d.get('sim_seconds', 0) / 3600, 3)} h | "
                 f"{_f(d.get('stable_start', 0) / 3600, 3)} h | {_f(m.get('wall_seconds', 0), 0)} s | "
                 f"{m.get('failures', 0)} |")
    L += ["", f"Machine: {mach.get('platform', '?')}, {mach.get('processor', '?')}, {mach.get('cpus', '?')} CPUs.",
          ""]
    codes = {exp: m.get("code", {}) for exp, m in meta.items()}
    L += ["Code: " + "; ".join(f"{exp} git {c.get('git', '?')}, sources {c.get('sources_sha256', '?')}"
                              for exp, c in codes.items()) + "."]
    sittings = [s.get("code", {}) for m in meta.values() for s in m.get("sittings", [])]
    if len({c.get("sources_sha256") for c in [*codes.values(), *sittings]}) > 1:
        L += ["", "> **The phases ran on different versions of the code** (sources hash differs, between phases or "
              "between the sittings of a resumed phase, as each experiment.json's \"sittings\" lists them): "
              "compare them with care."]
    L += [""]
    if errors:
        L += ["**Failed trials** (traceback in each directory's error.txt):", ""]
        L += [f"- {d}" for ds in errors.values() for d in ds] + [""]
    return L


def render(out: Path, aggregates: dict, meta: dict, errors: dict, c: dict, c_source: str, c_origin: dict) -> str:
    L = title_lines(meta) + verdict_lines(aggregates) + run_lines(meta, errors)
    for exp, agg in aggregates.items():
        if exp == "calibrate":
            continue
        m = meta.get(exp, {})
        L += [f"## {agg['section']} {TITLES[exp]}", ""]
        L += [f"{agg['robots']} robots, task values {' / '.join(f'{v:g}' for v in agg['values'])} "
              f"(high-value circuit: {agg['high_circuit']}); trials per group: "
              f"{', '.join(f'{GROUP_NAMES.get(g, g)} {n}' for g, n in agg['trials'].items())}.", ""]
        if m.get("removals"):
            rem = m["removals"]
            L += ["Removed robot per trial (seeded): " + ", ".join(
                f"{k}: {v['robot']}" + ("" if v["why"].startswith("dedicated") else " (fallback)")
                for k, v in sorted(rem.items(), key=lambda kv: int(kv[0]))) + ".", ""]
        L += ["### Time distribution in the stable period", ""] + _state_table_md(exp, agg)
        L += ["", f"![time distribution](figures/{exp}-states.png)", ""]
        L += ["### Performance", "",
              "| group | stable period | convergence period | first window | % of best static |",
              "|---|---|---|---|---|"]
        best = agg["best_static"]
        for label, perf in agg["performance"].items():
            pct = (100.0 * perf["stable"]["mean"] / best["performance"]
                   if best["performance"] and perf["stable"]["mean"] is not None else None)
            name = {"A": "A (learning)", "R": "R (random)", "S": f"S (static {agg.get('static_allocation', '')})"}
            L.append(f"| {name.get(label, label)} | {_ms(perf['stable'], 2)} | {_ms(perf['convergence'], 2)} | "
                     f"{_ms(perf['early'], 2)} | {_f(pct)} |")
        L += ["", "Weighted deliveries per simulated minute (10 high-value, 1 low-value). \"First window\": the first "
              f"{_f(m.get('durations', {}).get('early_s', 0) / 60, 1)} simulated minutes of the trial."]
        if best["best"]:
            L += ["", f"Best static allocation for {agg['robots']} robots by exhaustive search over c(n, m): "
                  f"**{best['best']}**, predicted {_f(best['performance'], 2)} /min; the learning group reaches "
                  f"**{_f(agg['A_percent_of_best_static'])}%** of it in the stable period."
                  + (f" Allocations without data: {', '.join(best['missing'])}." if best["missing"] else "")]
            if agg.get("static_predicted") is not None:
                L += [f"The static group's {agg['static_allocation']} is predicted at "
                      f"{_f(agg['static_predicted'], 2)} /min from c(n, m)."]
        L += ["", f"![performance](figures/{exp}-performance.png)", "", "### The paper's claims", "",
              "| id "
              "| paper's statement | our numbers (mean ± sd, n) | test | t | p | verdict | on the paper's tables |",
              "|---|---|---|---|---|---|---|---|"]
        for cl in agg["claims"]:
            L += _claim_lines(cl)
        if agg.get("policies"):
            pol = agg["policies"]
            kinds = sorted(set(pol["start"]) | set(pol["end"]))
            L += ["", "### Greedy policies of the learning robots", "",
                  "Source circuit → sink circuit of the greedy actions (not carrying → carrying). The one-bit state "
                  "allows a robot to pick up on one circuit and deliver on the other.", "",
                  "| | " + " | ".join(k.replace("->", "→") for k in kinds) + " |", "|---|" + "---|" * len(kinds)]
            for when in ("start", "end"):
                if pol[when]:
                    L.append(f"| {when} | " + " | ".join(str(pol[when].get(k, 0)) for k in kinds) + " |")
            L += ["", f"Robots counted over all trials: {pol['robots']}."]
        if agg.get("timeline"):
            rows = agg["timeline"]
            L += ["", "### Vacancy-chain timeline", "",
                  f"Dedicated circuit = the circuit of the greedy source action (argmax of Q[not carrying]). "
                  f"A lasting move: the robot then spends at least 75% of the next "
                  f"{_f(rows[0]['window_s'] / 60, 0)} simulated minutes on the new circuit.", "",
                  "| trial | removed | dedicated to high: start → end | low → high | high → low | first lasting "
                  "move onto high (robot, h) | lasting moves |", "|---|---|---|---|---|---|---|"]
            for r in rows:
                first = r["first_lasting_onto_high"]
                L.append(f"| {r['trial']} | {r['removed'] or '–'} | {r['dedicated_high_start']} → "
                         f"{r['dedicated_high_end']} | {' '.join(r['to_high']) or '–'} | "
                         f"{' '.join(r['to_low']) or '–'} | "
                         f"{(first['robot'] + ', ' + _f(first['t'] / 3600, 2)) if first else '–'} | "
                         f"{len(r['lasting_moves'])} |")
            filled = sum(1 for r in rows if r["dedicated_high_end"] > r["dedicated_high_start"])
            L += ["", f"In {filled} of {len(rows)} trials more robots were dedicated to the high-value circuit at "
                  f"the end than at the start (a vacancy filled).", ""]
            L += _filling_lines(agg.get("filling"))
            L += [f"![timeline](figures/{exp}-timeline.png)", ""]
        if agg.get("distraction"):
            L += [""] + distraction.report_lines(agg["distraction"])
        L.append("")
    # beyond the paper
    L += ["## Completion frequencies c(n, m)", "", f"Source: {c_source}.", "",
          "| circuit | " + " | ".join(f"m={m}" for m in range(7)) + " |", "|---|" + "---|" * 7]
    for n, row in sorted(c.items()):
        cells = []
        for mm in range(7):
            v = row.get(mm)
            mark = "*" if c_origin.get(f"{n}:{mm}") == "fallback" else ""
            cells.append(f"{_f(v, 2)}{mark}" if v is not None else "–")
        L.append(f"| {n} | " + " | ".join(cells) + " |")
    L += ["", "Deliveries per simulated minute on circuit n with m robots on it"
          + (" (* from random trials)." if any(v == "fallback" for v in c_origin.values()) else ".")]
    if c_origin:
        L += ["", "Estimated, not measured: static trials only cover the baselines' allocations, and random robots "
              "(which may pick up on one circuit and deliver on the other) only approximate \"m robots serving "
              "circuit n\"; cells with fewer than 20 deliveries are left out. `vchain experiment calibrate --out "
              "DIR` measures every static allocation of 6 and 5 robots and writes DIR/calibration.json, which the "
              "report then uses."]
    L += [""]
    L += ["## The paper's claims on the paper's own numbers", "",
          "Welch's t-test on Tables 1-4 (mean, sd, n = 20). Where a claim fails here, the paper's tables do not "
          "support it at the 90% level either.", "",
          "| claim | comparison | t | p | verdict |", "|---|---|---|---|---|"]
    for r in stats.paper_self_check():
        L.append(f"| {r['id']} | {r['comparison']} | {_f(r['statistic'], 2)} | {_p(r['p'])} | {r['verdict']} |")
    L += ["", "## Choices made here", "",
          "- Each phase restarts the world with its robots at the start poses, loading the Q-tables the source "
          "trial ended with (as the paper describes). The removal is therefore at t = 0; the \"first window\" "
          "includes the robots' first drive to a target.",
          "- The removed robot (6.2: dedicated to the high-value circuit; 6.3: to the low-value one) is chosen at "
          "random (seeded) among the source trial's robots whose greedy source action serves that circuit; if "
          "none does, the robot with the largest Q difference in favour of that circuit.",
          "- Static baselines: 6.2 uses 2:3 (the six-robot 3:3 less the removed high-value robot), 6.3 uses 3:2.",
          "- 6.4 runs 5 h (the paper gives only the 50-min convergence period); its random baseline runs under the "
          "swapped values; h counts robots on the new high-value circuit (circuit 2).",
          "- The random and static baselines of a phase use the same robot ids (start poses) as the learning trial "
          "with the same index, with their own seeds.",
          "- Standard deviations are sample sds (ddof = 1).", ""]
    return "\n".join(L) + "\n"
