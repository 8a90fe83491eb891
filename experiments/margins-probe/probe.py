"""Probe: per-leg avoidances by leg kind, for a group started from given Q-tables."""

import statistics
import tomllib
from collections import defaultdict
from pathlib import Path
from robot_agent.node import AgentOptions
from tools.run.inproc import run_inproc
from world import protocol as wire
from world.protocol.scenario import from_dict, validate


def scenario_from(base_toml, overrides):
    table = tomllib.loads(Path(base_toml).read_text()) if base_toml else {}
    for dotted, v in overrides.items():
        *path, leaf = dotted.split(".")
        t = table
        for p in path:
            t = t.setdefault(p, {})
        t[leaf] = v
    return validate(from_dict(table))


def probe(scn, qdir, robots, controller, seed, sim_s, start_s, circuits=None):
    opts = [
        AgentOptions(
            robot_id=r,
            controller=controller,
            seed=seed,
            circuit=(circuits[i] if circuits else 1),
            qtable=(Path(qdir) / f"{r}.json") if qdir else None,
        )
        for i, r in enumerate(robots)
    ]
    tallies = defaultdict(list)
    arrivals = defaultdict(list)

    def on_message(key, msg):
        if key.endswith("/status"):
            tallies[msg.robot_id].append((msg.stamp_ns, msg.avoidances, msg.carrying))
        elif isinstance(msg, wire.ArrivalEvent):
            arrivals[msg.robot_id].append((msg.stamp_ns, msg.target, msg.circuit))

    run_inproc(scn, opts, seed, sim_s, on_message=on_message)
    circ = {b.id: b.circuit for b in scn.beacons}
    role = {b.id: b.role for b in scn.beacons}
    legs = []  # (robot, from_id, to_id, avoidances, seconds, t)
    for r in robots:
        arr = arrivals[r]
        tal = tallies[r]
        # status at start + one per arrival; align by index: tal[k] is after arrival k-1
        counts = [c for _, c, _ in tal]
        for k in range(1, len(arr)):
            if k + 1 >= len(counts):
                break
            a = counts[k + 1] - counts[k]
            t0, t1 = arr[k - 1][0], arr[k][0]
            if t1 / 1e9 >= start_s:
                legs.append((r, arr[k - 1][1], arr[k][1], a, (t1 - t0) / 1e9, t1 / 1e9))
    return legs, circ, role


def summarize(legs, circ, role, home):
    agg = defaultdict(list)
    tim = defaultdict(list)
    for r, f, t, a, s, _ in legs:
        kind = f"{'own' if circ[f] == circ[t] else 'chg'} {role[f][:2]}{circ[f]}->{role[t][:2]}{circ[t]}"
        agg[(home.get(r), kind)].append(a)
        tim[(home.get(r), kind)].append(s)
    for k in sorted(agg, key=str):
        v = agg[k]
        print(
            f"  home {k[0]} {k[1]:24s} n={len(v):5d} avoid {statistics.fmean(v):5.2f}"
            f"  secs {statistics.fmean(tim[k]):5.1f}"
        )
