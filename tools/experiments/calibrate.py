"""`vchain calibrate`: measure c(n, m), the interference i(n, m) and the slot values behind r1, r2 and p.

The paper (Section 4.1) chose r1 = 17, r2 = 14 and p = 3 from measured interference: about 4 avoidances per
traversal with 3 robots on a circuit and about 6 with 4. A service slot is then worth s(n, m) = r_n - p i(n, m)
(Eq. 2) to a robot, and the values must satisfy

    Eq. 3   for all x, y: s(x, 4) < s(y, 3)   (no circuit attracts a fourth robot while a third slot is open)
    Eq. 4   s(low, 3) < s(high, 3)            (a vacancy on the high-value circuit is filled from the low one)

This command runs the static allocations m:(6-m) of six robots, m = 1..5 (so each circuit is measured with 1 to 5
robots while the rest of the 6-robot group serves the other one), K repeats each with their own seeds, in
parallel through the engine (tools.experiments.engine). With N robots (--robots) over C circuits it runs, for each
circuit n and m = 1..N-C+1, m robots on n and the other N-m spread as evenly as possible over the other circuits
(the lower-numbered ones taking what is left over), each allocation once: 1:4:4, 2:4:3, ..., 4:1:4, ... for nine
robots over three circuits, m:(N-m) for two. From each trial's result.json it measures after the warm-up:

    c(n, m)   deliveries per simulated minute on circuit n
    i(n, m)   avoidances per traversal of the robots on circuit n: the sum of their avoidances during the
              traversals completed after the warm-up over the number of those traversals (arrivals); results
              without the per-period counts fall back to the whole trial, and the output says which was used
    s(n, m)   r_n - p i(n, m) (Eq. 2), and the marginal slot value of Eq. 1, (c(n, m) - c(n, m - 1)) v_n with
              c(n, 0) = 0 and v_n = r_n

Cells pool the repeats (ratio estimators: total deliveries / total minutes, total avoidances / total arrivals); over
three circuits or more a cell (n, m) pools every allocation with m robots on n, however the rest are split.
Eqs. 3 and 4 are stated over every circuit: Eq. 3 for all x, y; Eq. 4 for the high-value circuit against each of the
others (a vacancy on it is filled from any other). A check that needs a robot count the allocations cannot put on a
circuit (m > N-C+1: with 4 robots over 2 circuits, no circuit has 4) is reported N/A, neither PASS nor FAIL.

`--out FILE` writes the calibration JSON that tools.experiments.allocation.load_calibration reads (see its docstring).
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from datetime import datetime, UTC
from pathlib import Path
from typing import TYPE_CHECKING

from tools.errors import InputError
from tools.experiments import margins

if TYPE_CHECKING:
    from tools.experiments.engine import Engine

ROBOTS = 6
PAPER_INTERFERENCE = {3: 4.0, 4: 6.0}   # Section 4.1: i(n, 3) ~ 4 and i(n, 4) ~ 6 avoidances per traversal
TOLERANCE = 0.25                        # "within 25%" of the paper's figures
AFTER_WARMUP, WHOLE_TRIAL, MIXED = "after the warm-up", "over the whole trial", "mixed"


@dataclass(frozen=True)
class CalibrationOptions:
    """What `vchain calibrate` runs: every option but where (the engine's) and how it prints."""
    sim_seconds: float = 3600.0      # per trial, warm-up included
    warmup_s: float = 300.0          # left out of c and i
    repeats: int = 2                 # trials per allocation, each with its own seed
    seed: int = 0
    trials_dir: Path | None = None   # where the trials' files go; None: runs/calibrate-<date>-<time>
    scenario: Path | None = None     # scenario TOML; None: the paper's
    out: Path | None = None          # the calibration file to write, unless a trial failed
    resume: bool = False             # keep the trials in trials_dir whose result.json exists
    margins: bool = False            # also measure the learners' decision margins (tools/experiments/margins.py)
    margin_repeats: int = 8          # trials per allocation of the margins
    robots: int = ROBOTS             # the group size of every static allocation


# ---------------------------------------------------------------- the trials
def most_on_one(robots: int, circuits: int = 2) -> int:
    """The most robots the allocations put on one circuit: every other circuit keeps at least one."""
    return robots - (circuits - 1)


def allocations(robots: int = ROBOTS, circuits: int = 2) -> list[tuple[int, ...]]:
    """Robots on circuits 1..circuits: for each circuit n and m = 1..most_on_one, m on n and the rest spread as
    evenly as possible over the others, each allocation once; (m, robots - m) for m = 1..robots - 1 on two."""
    out: list[tuple[int, ...]] = []
    for n in range(circuits):
        for m in range(1, most_on_one(robots, circuits) + 1):
            share, extra = divmod(robots - m, circuits - 1)
            rest = [share + 1] * extra + [share] * (circuits - 1 - extra)
            counts = (*rest[:n], m, *rest[n:])
            if counts not in out:
                out.append(counts)
    return out


def check_group(robots: int, circuits: int, with_margins: bool = False) -> None:
    """An InputError unless the allocations can run: two circuits or more, a robot for each, and the margins'
    allocations (tools/experiments/margins.py) are two circuits'."""
    if circuits < 2:
        raise InputError(f"calibration needs a scenario with two circuits or more, not {circuits}")
    if robots < circuits:
        raise InputError(f"calibrating {circuits} circuits needs at least {circuits} robots (one on each), "
                         f"not {robots}")
    if with_margins and circuits != 2:
        raise InputError(f"the decision margins are measured on two circuits, the scenario has {circuits}")


def allocation_name(counts: tuple[int, ...], sep: str = ":") -> str:
    return sep.join(map(str, counts))


def robot_circuits(counts: tuple[int, ...]) -> tuple[int, ...]:
    """Each robot's circuit, in robot order, for an allocation of counts on circuits 1, 2, ...: (1, 1, 2) for 2:1."""
    return tuple(n for n, m in enumerate(counts, start=1) for _ in range(m))


def build_specs(sim_seconds: float, warmup_s: float, repeats: int, seed: int, trials_dir: Path,
                scenario: Path | None, robots: int = ROBOTS, circuits: int = 2) -> list:
    from tools.experiments.trials import TrialSpec, trial_seed

    ids = tuple(f"r{i}" for i in range(robots))
    specs = []
    for counts in allocations(robots, circuits):
        group = f"static-{allocation_name(counts, '-')}"
        serving = robot_circuits(counts)
        for k in range(repeats):
            specs.append(TrialSpec(
                experiment="calibrate", group=group, trial=k, seed=trial_seed(seed, f"calibrate:{group}", k),
                robot_ids=ids, controller="static", sim_seconds=sim_seconds, stable_start=warmup_s,
                out_dir=Path(trials_dir) / group / f"trial-{k:03d}", circuits=serving,
                bin_s=max(30.0, min(300.0, sim_seconds / 4)), scenario=scenario))
    return specs


# ---------------------------------------------------------------- the arithmetic
def _ratio(a: float, b: float) -> float | None:
    return a / b if b > 0 else None


def _sd(xs: list[float]) -> float | None:
    if len(xs) < 2:
        return None
    mean = sum(xs) / len(xs)
    return math.sqrt(sum((x - mean) ** 2 for x in xs) / (len(xs) - 1))


def measure(results: list[dict], values: tuple[float, ...], punishment: float) -> dict:
    """The table from finished trial results (result.json records of static trials).

    Returns {"table": {n: {m: cell}}, "basis": AFTER_WARMUP | WHOLE_TRIAL | MIXED, "values", "punishment"}; a cell
    holds c, i, s, marginal_slot_value, the pooled counts and the sd over trials of c and i.
    """
    pooled: dict[tuple[int, int], dict] = {}
    bases: set[str] = set()
    for result in results:
        spec = result["spec"]
        ids, circuits = list(spec["robot_ids"]), list(spec["circuits"])
        stable = result["stable"]
        minutes = float(stable["duration_s"]) / 60.0
        per_period = result.get("avoidances_stable") is not None and result.get("arrivals_stable") is not None
        bases.add(AFTER_WARMUP if per_period else WHOLE_TRIAL)
        avoid = result["avoidances_stable"] if per_period else result["avoidances"]
        arrive = result["arrivals_stable"] if per_period else result["arrivals"]
        for n in sorted(set(circuits)):
            on = [r for r, c in zip(ids, circuits) if c == n]
            deliveries = float(stable["deliveries"].get(str(n), 0))
            avoidances = float(sum(avoid.get(r, 0) for r in on))
            arrivals = float(sum(arrive.get(r, {}).get("pickups", 0) + arrive.get(r, {}).get("deliveries", 0)
                                 for r in on))
            cell = pooled.setdefault((n, len(on)), {"trials": 0, "minutes": 0.0, "deliveries": 0.0,
                                                     "avoidances": 0.0, "arrivals": 0.0, "c_trials": [],
                                                     "i_trials": []})
            cell["trials"] += 1
            cell["minutes"] += minutes
            cell["deliveries"] += deliveries
            cell["avoidances"] += avoidances
            cell["arrivals"] += arrivals
            if minutes > 0:
                cell["c_trials"].append(deliveries / minutes)
            if arrivals > 0:
                cell["i_trials"].append(avoidances / arrivals)
    table: dict[int, dict[int, dict]] = {}
    for (n, m), cell in sorted(pooled.items()):
        r_n = float(values[n - 1])
        c = _ratio(cell["deliveries"], cell["minutes"])
        i = _ratio(cell["avoidances"], cell["arrivals"])
        table.setdefault(n, {})[m] = {
            "c": c, "i": i, "s": None if i is None else r_n - punishment * i,
            "trials": cell["trials"], "minutes": cell["minutes"], "deliveries": cell["deliveries"],
            "avoidances": cell["avoidances"], "arrivals": cell["arrivals"],
            "c_sd": _sd(cell["c_trials"]), "i_sd": _sd(cell["i_trials"])}
    for n, row in table.items():
        r_n = float(values[n - 1])
        for m, cell in row.items():
            previous = 0.0 if m == 1 else row.get(m - 1, {}).get("c")
            cell["marginal_slot_value"] = (None if cell["c"] is None or previous is None
                                           else (cell["c"] - previous) * r_n)
    basis = MIXED if len(bases) > 1 else (bases.pop() if bases else AFTER_WARMUP)
    return {"table": table, "basis": basis, "values": [float(v) for v in values], "punishment": float(punishment)}


def _get(table: dict, n: int, m: int, key: str) -> float | None:
    return table.get(n, {}).get(m, {}).get(key)


def _missing(table: dict, cells: list[tuple[int, int]], key: str) -> list[str]:
    return [f"{key}({n},{m})" for n, m in cells if _get(table, n, m, key) is None]


def verdicts(measured: dict, robots: int | None = None) -> list[dict]:
    """Eq. 3, Eq. 4 and the 25% checks of i(n, 3) and i(n, 4) against the paper's 4 and 6, as PASS/FAIL lines.

    Given the group size, a check needing more robots on a circuit than the allocations put there is N/A ("pass"
    None); without it a cell not measured fails.
    """
    table, values = measured["table"], measured["values"]
    circuits = list(range(1, len(values) + 1))
    high = 1 + max(range(len(values)), key=lambda k: (values[k], -k))
    most = most_on_one(robots, len(circuits)) if robots is not None else math.inf
    beyond = f"not applicable: {robots} robots over {len(circuits)} circuits put at most {most} on one"
    out = []

    cells = [(n, m) for m in (4, 3) for n in circuits]
    missing = _missing(table, cells, "s")
    if most < 4:
        out.append({"check": "eq3", "pass": None, "text": f"Eq. 3 s(x,4) < s(y,3) for all x, y: {beyond}"})
    elif missing:
        out.append({"check": "eq3", "pass": False,
                    "text": f"Eq. 3 s(x,4) < s(y,3) for all x, y: cannot be checked, not measured: "
                            f"{', '.join(missing)}"})
    else:
        worst4 = max(circuits, key=lambda n: table[n][4]["s"])
        worst3 = min(circuits, key=lambda n: table[n][3]["s"])
        s4, s3 = table[worst4][4]["s"], table[worst3][3]["s"]
        ok = s4 < s3
        out.append({"check": "eq3", "pass": ok, "max_s4": s4, "min_s3": s3,
                    "text": f"Eq. 3 s(x,4) < s(y,3) for all x, y: max s(x,4) = s({worst4},4) = {s4:.2f} "
                            f"{'<' if ok else '>='} min s(y,3) = s({worst3},3) = {s3:.2f}"})

    others = [n for n in circuits if n != high]
    missing = _missing(table, [(n, 3) for n in circuits], "s")
    if most < 3:
        out.append({"check": "eq4", "pass": None, "text": f"Eq. 4 s(low,3) < s(high,3): {beyond}"})
    elif missing:
        out.append({"check": "eq4", "pass": False,
                    "text": f"Eq. 4 s(low,3) < s(high,3): cannot be checked, not measured: {', '.join(missing)}"})
    else:
        sh = table[high][3]["s"]
        ok = all(table[n][3]["s"] < sh for n in others)
        parts = ", ".join(f"s({n},3) = {table[n][3]['s']:.2f}" for n in others)
        out.append({"check": "eq4", "pass": ok, "high": high,
                    "text": f"Eq. 4 s(low,3) < s(high,3), circuit {high} high-value: {parts} "
                            f"{'<' if ok else 'not <'} s({high},3) = {sh:.2f}"})

    for m, paper in PAPER_INTERFERENCE.items():
        lo, hi = paper * (1 - TOLERANCE), paper * (1 + TOLERANCE)
        for n in circuits:
            i = _get(table, n, m, "i")
            name = f"i({n},{m})"
            if m > most:
                out.append({"check": name, "pass": None, "paper": paper,
                            "text": f"{name} within {TOLERANCE:.0%} of the paper's {paper:g}: {beyond}"})
                continue
            if i is None:
                out.append({"check": name, "pass": False, "paper": paper,
                            "text": f"{name} within {TOLERANCE:.0%} of the paper's {paper:g}: not measured"})
                continue
            ok = lo <= i <= hi
            out.append({"check": name, "pass": ok, "value": i, "paper": paper,
                        "deviation": (i - paper) / paper,
                        "text": f"{name} = {i:.2f} avoidances per traversal, {(i - paper) / paper:+.0%} from the "
                                f"paper's {paper:g} ({'within' if ok else 'outside'} {lo:g}-{hi:g})"})
    for v in out:
        label = "N/A" if v["pass"] is None else "PASS" if v["pass"] else "FAIL"
        v["line"] = f"{label:<4}  {v['text']}"
    return out


# ---------------------------------------------------------------- output
def _cell(v: float | None, digits: int = 2) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _allocations_phrase(robots: int, circuits: int) -> str:
    if circuits == 2:
        return f"static allocations m:{robots}-m for m = 1..{robots - 1}"
    return (f"over {circuits} circuits, static allocations with m = 1..{most_on_one(robots, circuits)} robots on "
            f"one circuit and the rest spread evenly")


def _allocations_line(robots: int, circuits: int) -> list[str]:
    """For three circuits or more, which allocations ran (two circuits' m:N-m say it already)."""
    if circuits == 2:
        return []
    return [f"allocations (robots on circuits {allocation_name(tuple(range(1, circuits + 1)))}): "
            + ", ".join(allocation_name(a) for a in allocations(robots, circuits))]


def format_report(record: dict) -> str:
    table, values, p = record["table"], record["values"], record["punishment"]
    s = record["settings"]
    ms = list(range(1, most_on_one(s["robots"], len(values)) + 1))
    lines = [f"calibration: {s['robots']} robots, {_allocations_phrase(s['robots'], len(values))}, "
             f"{s['repeats']} repeat(s) each ({s['trials']} trials), {s['sim_hours']:g} simulated h per trial, "
             f"measured after a {s['warmup_minutes']:g} min warm-up",
             *_allocations_line(s["robots"], len(values)),
             f"values r = {', '.join(f'{v:g}' for v in values)}; punishment p = {p:g}; "
             f"interference i(n,m) = avoidances / traversals of the robots on circuit n, {record['basis']}",
             ""]
    rows = [("c(%d,m)  deliveries/min", "c", 2), ("i(%d,m)  avoid./traversal", "i", 2),
            ("s(%d,m)  r-p*i (Eq. 2)", "s", 2), ("ds(%d,m) dc*r (Eq. 1)", "marginal_slot_value", 2)]
    width = 26
    lines.append(" " * width + "".join(f"{'m=' + str(m):>8}" for m in ms))
    for label, key, digits in rows:
        for n in sorted(table):
            lines.append(f"{label % n:<{width}}" + "".join(f"{_cell(_get(table, n, m, key), digits):>8}"
                                                          for m in ms))
    lines.append("")
    lines += [v["line"] for v in record["verdicts"]]
    if record.get("margins") is not None:
        lines.append("")
        lines += margins.format_table(record["margins"])
        lines.append("")
        lines += [v["line"] for v in record["margin_verdicts"]]
    if record.get("failures"):
        lines.append("")
        lines.append(f"{len(record['failures'])} trial(s) failed; the table is from the others")
    lines.append("")
    lines.append(f"trials: {record['trials_dir']}")
    if record.get("out"):
        lines.append(f"calibration file: {record['out']}")
    return "\n".join(lines)


def calibration_file(record: dict) -> dict:
    """The calibration JSON (tools.experiments.allocation's format): completion_per_min plus i, s and the verdicts."""
    table = record["table"]

    def column(key: str, zero: bool = False) -> dict:
        out = {}
        for n, row in sorted(table.items()):
            cells = {0: 0.0} if zero else {}
            cells.update({m: cell[key] for m, cell in row.items() if cell[key] is not None})
            out[str(n)] = {str(m): v for m, v in sorted(cells.items())}
        return out

    s = record["settings"]
    robots, circuits = s["robots"], len(record["values"])
    ran = (f"static allocations m:{robots}-m of {robots} robots (m = 1..{robots - 1})" if circuits == 2 else
           f"static allocations of {robots} robots over {circuits} circuits (m = 1.."
           f"{most_on_one(robots, circuits)} on one circuit, the rest spread evenly)")
    return {
        "completion_per_min": column("c", zero=True),
        "interference_per_traversal": column("i"),
        "slot_value": column("s"),
        "marginal_slot_value": column("marginal_slot_value"),
        "values": record["values"],
        "punishment": record["punishment"],
        "interference_basis": record["basis"],
        "verdicts": {v["check"]: {"pass": v["pass"], "line": v["line"]}
                     for v in record["verdicts"] + record.get("margin_verdicts", [])},
        **({"decision_margins": record["margins"]} if record.get("margins") is not None else {}),
        "settings": s,
        "source": f"vchain calibrate: {ran}, {s['repeats']} repeat(s), {s['sim_hours']:g} h each, after a "
                  f"{s['warmup_minutes']:g} min warm-up; deliveries per simulated minute",
    }


def _json_ready(record: dict) -> dict:
    out = dict(record)
    out["table"] = {str(n): {str(m): cell for m, cell in row.items()} for n, row in record["table"].items()}
    return out


# ---------------------------------------------------------------- the command
def run_calibration(options: CalibrationOptions, engine: Engine) -> dict:
    """The trials, the table, the verdicts and the calibration file (options.out, unless a trial failed): the
    record that `vchain calibrate` prints, with "failures" listing the trials that failed."""
    from tools.experiments.experiments import command_line
    from tools.experiments.provenance import code_fingerprint
    from tools.experiments.trials import failures
    from world.protocol.scenario import load
    from world.protocol.scenario import scenario_path as packaged

    trials_dir = options.trials_dir or Path("runs") / f"calibrate-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    scenario_path = packaged(options.scenario).resolve() if options.scenario is not None else None   # or a name
    scenario = load(scenario_path)
    circuits = len(scenario.referee.circuit_values)
    check_group(options.robots, circuits, options.margins)
    specs = build_specs(options.sim_seconds, options.warmup_s, options.repeats, options.seed, trials_dir,
                        scenario_path, options.robots, circuits)
    if options.margins:
        specs += margins.build_specs(options.sim_seconds, options.warmup_s, options.margin_repeats, options.seed,
                                     trials_dir, scenario_path)
    code = code_fingerprint()   # before the trials: the sources they run
    started = time.monotonic()
    try:
        results = engine.run(specs, desc="calibrate", resume=options.resume)
    except KeyboardInterrupt:
        print(f"vchain calibrate: interrupted; finished trials are under {trials_dir}", file=sys.stderr)
        raise
    ok = [r for r in results if "error" not in r]
    values, punishment = tuple(scenario.referee.circuit_values), scenario.learning.punishment
    measured = measure([r for r in ok if r["spec"]["experiment"] == "calibrate"], values, punishment)
    decision = margins.measure([r for r in ok if r["spec"]["experiment"] == "margins"], values, punishment) \
        if options.margins else None
    record = {
        **measured,
        "settings": {"robots": options.robots, "sim_hours": options.sim_seconds / 3600.0,
                     "warmup_minutes": options.warmup_s / 60.0, "repeats": options.repeats, "trials": len(specs),
                     "seed": options.seed, "jobs": engine.jobs,
                     "scenario": None if scenario_path is None else str(scenario_path),
                     "allocations": [allocation_name(a) for a in allocations(options.robots, circuits)],
                     "margin_repeats": options.margin_repeats if options.margins else 0,
                     "command": command_line(), "code": code,
                     "wall_seconds": round(time.monotonic() - started, 1),
                     "finished": datetime.now(UTC).isoformat(timespec="seconds")},
        "verdicts": verdicts(measured, options.robots),
        "margins": decision,
        "margin_verdicts": margins.verdicts(decision) if decision is not None else [],
        "trials_dir": str(trials_dir),
        "failures": [{"trial": f"{f['spec']['group']}/trial {f['spec']['trial']}",
                      "error": (f["error"].strip().splitlines() or ["?"])[-1],
                      "traceback": str(Path(f["spec"]["out_dir"]) / "error.txt")} for f in failures(results)],
        "out": None,
    }
    if options.out is not None and not record["failures"]:
        options.out.write_text(json.dumps(calibration_file(record), indent=1) + "\n")
        record["out"] = str(options.out)
    return record


def print_calibration(record: dict, as_json: bool, out: Path | None) -> int:
    """The record as the report (or JSON) on stdout, failures on stderr; 1 when a trial failed, else 0."""
    print(json.dumps(_json_ready(record), indent=1) if as_json else format_report(record))
    for f in record["failures"]:
        print(f"FAILED calibrate/{f['trial']}: {f['error']} (traceback: {f['traceback']})", file=sys.stderr)
    if record["failures"]:
        unwritten = f"; {out} was not written" if out is not None else ""
        print(f"vchain calibrate: {len(record['failures'])} of {record['settings']['trials']} trial(s) failed"
              f"{unwritten}", file=sys.stderr)
        return 1
    return 0
