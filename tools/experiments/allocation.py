"""Beyond the paper: completion frequencies c(n, m), the best static allocation, and the allocation over time.

c(n, m) is the delivery frequency on circuit n (deliveries per simulated minute) while m robots serve it. We
measure "serve" as the paper's state does: a robot serves the circuit of its last target. For static robots that
is exact; for random robots (which may pick up on one circuit and deliver on the other) it is an approximation.

Calibration file format (JSON), e.g. written by `vchain experiment calibrate` or `vchain calibrate --out`:

    {"completion_per_min": {"1": {"0": 0.0, "1": 1.6, "2": 3.0, ...}, "2": {...}},
     "source": "free text"}

Only "completion_per_min" is required (and read by load_calibration). `vchain calibrate` adds, keyed the same way
(circuit -> robots -> value): "interference_per_traversal" i(n, m), "slot_value" s(n, m) = r_n - p i(n, m) and
"marginal_slot_value" (c(n, m) - c(n, m - 1)) r_n; and "values", "punishment", "interference_basis", "verdicts",
"settings" (see tools/experiments/calibrate.py).

The best static allocation is scored as the analysis scores a run (tools.analysis.states): a delivery weighs 10 on
the high-value circuit and 1 on every other, so over K circuits the weights are (10, 1, ..., 1) from the most
valuable circuit down, and a static allocation's score is comparable with a run's weighted deliveries per minute.
"""
from __future__ import annotations

import json
from pathlib import Path

from tools.analysis.states import PERFORMANCE_WEIGHTS, compositions, value_order
from world import protocol as wire

NS_PER_S = 1_000_000_000


# ---------------------------------------------------------------- c(n, m) from events
def occupancy(events, start_s: float = 0.0, end_s: float | None = None) -> dict[str, list[float]]:
    """{"n:m": [minutes, deliveries]}: time with m robots' last target on circuit n, and deliveries there meanwhile.

    Only time in which every present robot has reached some target counts (as for the h:l states).
    """
    start_ns = int(start_s * NS_PER_S)
    end_ns = None if end_s is None else int(end_s * NS_PER_S)
    present: set[str] = set()
    last: dict[str, int] = {}
    circuits = 0
    clock: int | None = None
    table: dict[str, list[float]] = {}

    def counts() -> dict[int, int] | None:
        if not present or any(r not in last for r in present):
            return None
        return {n: sum(1 for r in present if last[r] == n) for n in range(1, circuits + 1)}

    for msg in events:
        stamp = max(msg.stamp_ns, start_ns)
        if end_ns is not None:
            stamp = min(stamp, end_ns)
        if clock is not None and stamp > clock:
            occupied = counts()
            if occupied is not None:
                for n, m in occupied.items():
                    cell = table.setdefault(f"{n}:{m}", [0.0, 0.0])
                    cell[0] += (stamp - clock) / NS_PER_S / 60.0
        clock = stamp if clock is None else max(clock, stamp)
        if isinstance(msg, wire.ValuesEvent):
            circuits = len(msg.values)
        elif isinstance(msg, wire.JoinEvent):
            present.add(msg.robot_id)
        elif isinstance(msg, wire.RemovalEvent):
            present.discard(msg.robot_id)
            last.pop(msg.robot_id, None)
        elif isinstance(msg, wire.ArrivalEvent):
            inside = msg.stamp_ns >= start_ns and (end_ns is None or msg.stamp_ns <= end_ns)
            occupied = counts()
            if msg.delivery and inside and occupied is not None:
                m = occupied.get(msg.circuit, 0)
                table.setdefault(f"{msg.circuit}:{m}", [0.0, 0.0])[1] += 1
            last[msg.robot_id] = msg.circuit
            circuits = max(circuits, msg.circuit)
    return table


def completion_table(occupancies: list[dict], min_minutes: float = 0.0, min_deliveries: float = 0.0
                     ) -> dict[int, dict[int, float]]:
    """Pool occupancy records (ratio estimator: total deliveries / total minutes); c(n, 0) is 0.

    Cells with fewer than min_minutes or min_deliveries in total are left out (too few to estimate).
    """
    minutes: dict[tuple[int, int], float] = {}
    deliveries: dict[tuple[int, int], float] = {}
    for record in occupancies:
        for key, (mins, dels) in record.items():
            n, m = (int(x) for x in key.split(":"))
            minutes[(n, m)] = minutes.get((n, m), 0.0) + mins
            deliveries[(n, m)] = deliveries.get((n, m), 0.0) + dels
    table: dict[int, dict[int, float]] = {}
    for (n, m), mins in minutes.items():
        if m == 0:
            table.setdefault(n, {})[0] = 0.0
        elif mins > min_minutes and mins > 0 and deliveries[(n, m)] >= min_deliveries:
            table.setdefault(n, {})[m] = deliveries[(n, m)] / mins
    for n in table:
        table[n][0] = 0.0
    return table


def merge_tables(primary: dict[int, dict[int, float]], fallback: dict[int, dict[int, float]]
                 ) -> tuple[dict[int, dict[int, float]], dict[str, str]]:
    """primary's entries, completed from fallback's; also which one each entry came from."""
    merged: dict[int, dict[int, float]] = {}
    origin: dict[str, str] = {}
    for n in sorted(set(primary) | set(fallback)):
        for m in sorted(set(primary.get(n, {})) | set(fallback.get(n, {}))):
            if m in primary.get(n, {}):
                merged.setdefault(n, {})[m] = primary[n][m]
                origin[f"{n}:{m}"] = "primary"
            else:
                merged.setdefault(n, {})[m] = fallback[n][m]
                origin[f"{n}:{m}"] = "fallback"
    return merged, origin


def load_calibration(path: Path) -> dict[int, dict[int, float]]:
    """A calibration file (see the module docstring) as {circuit: {robots: deliveries per minute}}."""
    try:
        record = json.loads(Path(path).read_text())
        raw = record["completion_per_min"]
        table = {int(n): {int(m): float(v) for m, v in row.items()} for n, row in raw.items()}
    except FileNotFoundError:
        raise ValueError(f"{path}: no such calibration file") from None
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"{path}: not a calibration file ({exc.__class__.__name__}: {exc})") from None
    for n, row in table.items():
        row.setdefault(0, 0.0)
        if any(v < 0 or v != v for v in row.values()) or any(m < 0 for m in row):
            raise ValueError(f"{path}: circuit {n}: frequencies and robot counts must be non-negative")
    return table


def table_to_json(table: dict[int, dict[int, float]]) -> dict:
    return {str(n): {str(m): v for m, v in sorted(row.items())} for n, row in sorted(table.items())}


# ---------------------------------------------------------------- the best static allocation
def best_static(c: dict[int, dict[int, float]], robots: int, high: int, low: int,
                weights: tuple[float, float] = (10.0, 1.0)) -> dict:
    """Exhaustive search over h + l = robots of weights[0] * c(high, h) + weights[1] * c(low, l).

    Allocations needing a c(n, m) that is not in the table are skipped and listed under "missing".
    """
    candidates, missing = [], []
    for h in range(robots + 1):
        l = robots - h
        ch, cl = c.get(high, {}).get(h, 0.0 if h == 0 else None), c.get(low, {}).get(l, 0.0 if l == 0 else None)
        if ch is None or cl is None:
            missing.append(f"{h}:{l}")
            continue
        candidates.append({"h": h, "l": l, "performance": weights[0] * ch + weights[1] * cl})
    if not candidates:
        return {"best": None, "performance": None, "candidates": [], "missing": missing}
    best = max(candidates, key=lambda r: (r["performance"], -r["h"]))
    return {"best": f"{best['h']}:{best['l']}", "performance": best["performance"], "candidates": candidates,
            "missing": missing}


def circuit_weights(values) -> tuple[float, ...]:
    """The weight of a delivery on each circuit, from the most valuable down: the analysis's (10, 1, ..., 1)."""
    return (PERFORMANCE_WEIGHTS[0],) + (PERFORMANCE_WEIGHTS[1],) * (len(values) - 1)


def best_static_over(c: dict[int, dict[int, float]], robots: int, values, weights=None) -> dict:
    """Exhaustive search over every composition of `robots` into one count per circuit of
    sum_n weights_n * c(n, m_n); circuits, counts and weights from the most valuable circuit down (value_order).

    weights defaults to circuit_weights(values). "best" and each candidate's "state" are in the h:m:l form of the
    analysis's states; for two circuits best and performance are best_static's. Allocations needing a c(n, m)
    that is not in the table are skipped and listed under "missing".
    """
    if not values:
        raise ValueError("no circuit values: the search needs one per circuit")
    order = value_order(values, len(values))
    weights = circuit_weights(values) if weights is None else tuple(weights)
    if len(weights) != len(order):
        raise ValueError(f"{len(weights)} weights for {len(order)} circuits")
    candidates, missing = [], []
    for counts in compositions(robots, len(order)):
        state = ":".join(map(str, counts))
        rates = [c.get(n, {}).get(m, 0.0 if m == 0 else None) for n, m in zip(order, counts, strict=True)]
        if None in rates:
            missing.append(state)
            continue
        candidates.append({"state": state, "counts": list(counts),
                           "performance": sum(w * r for w, r in zip(weights, rates, strict=True))})
    # ties go to fewer robots on the more valuable circuits, as best_static's go to fewer on the high-value one
    best = max(candidates, key=lambda r: (r["performance"], *(-m for m in r["counts"])),
               default={"state": None, "performance": None})
    return {"best": best["state"], "performance": best["performance"], "candidates": candidates,
            "missing": missing, "order": order, "weights": list(weights)}


def state_mix(c: dict[int, dict[int, float]], shares: dict[str, float], values, weights=None) -> dict:
    """What c(n, m) predicts for a group that spends each state's share of the time (states in the h:m:l form,
    shares in any unit) serving that state's allocation, as static robots would: the share-weighted mean of
    best_static_over's scores. A group's measured performance over this is its efficiency within its states;
    static robots score about 1, and what learners lose to exploring the other circuits shows below it.

    States without calibrated rates are left out of the mean and their share returned as "uncovered".
    """
    robots = {sum(map(int, state.split(":"))) for state in shares}
    scores = {cand["state"]: cand["performance"] for n in robots
              for cand in best_static_over(c, n, values, weights)["candidates"]}
    covered = {state: share for state, share in shares.items() if state in scores and share > 0}
    total = sum(share for share in shares.values() if share > 0)
    weight = sum(covered.values())
    return {"performance": sum(scores[s] * share for s, share in covered.items()) / weight if weight else None,
            "uncovered": (total - weight) / total if total else 0.0}


# ---------------------------------------------------------------- allocation over time
def circuit_segments(moves: list, robot_ids: list[str], last_circuit: dict[str, int | None], end_s: float
                     ) -> dict[str, list[tuple[float, float, int]]]:
    """Each robot's circuit (of its last target) as (from s, to s, circuit) segments, from a Summary's moves.

    Before a robot's first move it is on that move's origin circuit (from 0 s, i.e. its first leg included).
    """
    by_robot: dict[str, list] = {r: [] for r in robot_ids}
    for t, robot, origin, target in moves:
        by_robot.setdefault(robot, []).append((float(t), int(origin), int(target)))
    segments: dict[str, list[tuple[float, float, int]]] = {}
    for robot, rows in by_robot.items():
        rows.sort()
        if not rows:
            circuit = last_circuit.get(robot)
            segments[robot] = [] if circuit is None else [(0.0, end_s, int(circuit))]
            continue
        out, t0, current = [], 0.0, rows[0][1]
        for t, _, target in rows:
            out.append((t0, t, current))
            t0, current = t, target
        out.append((t0, end_s, current))
        segments[robot] = [s for s in out if s[1] > s[0]]
    return segments


def share_on(segments: list[tuple[float, float, int]], circuit: int, a: float, b: float) -> float:
    covered = sum(max(0.0, min(t1, b) - max(t0, a)) for t0, t1, c in segments if c == circuit)
    return covered / (b - a) if b > a else 0.0


def lasting_moves(segments: dict[str, list[tuple[float, float, int]]], window_s: float, end_s: float,
                  share: float = 0.75) -> list[dict]:
    """Moves after which the robot spent at least `share` of the next `window_s` on the new circuit.

    A move needs at least half a window before the end to be judged. Exploration (epsilon 0.1) makes robots
    visit the other circuit every few legs; this filter keeps only the moves that changed where a robot works.
    """
    found = []
    for robot, segs in segments.items():
        for (_t0, _t1, c_prev), (u0, _u1, c_next) in zip(segs, segs[1:], strict=False):
            b = min(end_s, u0 + window_s)
            if b - u0 < window_s / 2:
                continue
            s = share_on(segs, c_next, u0, b)
            if c_next != c_prev and s >= share:
                found.append({"t": u0, "robot": robot, "from": c_prev, "to": c_next, "share": s})
    return sorted(found, key=lambda r: r["t"])


def count_on(segments: dict[str, list[tuple[float, float, int]]], circuit: int, end_s: float
             ) -> list[tuple[float, int]]:
    """Step series (time s, robots on `circuit`) from the segments."""
    times = sorted({0.0, end_s} | {t for segs in segments.values() for s in segs for t in s[:2]})
    out = []
    for t in times[:-1]:
        out.append((t, sum(1 for segs in segments.values() for t0, t1, c in segs if c == circuit and t0 <= t < t1)))
    if out:
        out.append((times[-1], out[-1][1]))   # the value holds to the end
    return out
