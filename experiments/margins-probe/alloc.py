"""Leg avoidances for a fixed allocation h:l of dedicated robots that keep exploring (alpha 0, epsilon 0.1)."""

import sys
import statistics
import tempfile
import argparse
from collections import defaultdict
from multiprocessing import Pool
from pathlib import Path

sys.path.insert(0, "experiments/margins-probe")
from probe import scenario_from, probe
from robot_agent.agent import actions_of
from robot_agent.policies import save_qtable
import numpy as np


def tables(scn, h, l, d):
    acts = actions_of(scn)
    robots, home = [], {}
    for i in range(h + l):
        c = 1 if i < h else 2
        q = np.zeros((2, len(acts)))
        for a in acts:
            q[0 if a.role == "source" else 1, a.index] = 1.0 if a.circuit == c else 0.0
        rid = f"r{i}"
        save_qtable(Path(d) / f"{rid}.json", rid, acts, q, 0)
        robots.append(rid)
        home[rid] = c
    return robots, home


def one(args):
    base, over, h, l, seed, sim = args
    over = dict(over)
    over["learning.alpha"] = 0.0
    scn = scenario_from(base, over)
    d = tempfile.mkdtemp()
    robots, home = tables(scn, h, l, d)
    legs, circ, role = probe(scn, d, robots, "vc", seed, sim, 300)
    return [(home[r], circ[f], role[f], circ[t], a, s) for r, f, t, a, s, _ in legs]


def measure(base, over, h, l, seeds, sim, pool):
    rows = [x for part in pool.map(one, [(base, over, h, l, s, sim) for s in seeds]) for x in part]
    agg = defaultdict(list)
    for home, cf, rf, ct, a, _s in rows:
        agg[(home, rf, "own" if cf == ct else "chg")].append(a)
    m = {k: statistics.fmean(v) for k, v in agg.items()}
    n = {k: len(v) for k, v in agg.items()}
    out = {}
    for home in (1, 2):
        for rf, name in (("sink", "E"), ("source", "L")):
            own, chg = m.get((home, rf, "own")), m.get((home, rf, "chg"))
            if own is None or chg is None:
                continue
            # reward margin of the change over the own leg, in avoidances: + means the change pays
            dr = (1.0 if home == 2 else -1.0) - (chg - own)
            out[f"c{home}{name}"] = (round(own, 2), round(chg, 2), n[(home, rf, "chg")], round(dr, 2))
    return out


def overrides(pairs) -> dict:
    """["path=value", ...] -> {path: value}, numbers as floats."""
    out = {}
    for pair in pairs:
        k, v = pair.split("=")
        try:
            v = float(v)
        except ValueError:
            pass
        out[k] = v
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--base", default="world/scenarios/block-1.85.toml")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--allocs", default="3:3,4:2,2:3,3:2")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--sim", type=float, default=3600)
    a = ap.parse_args()
    over = overrides(a.set)
    with Pool(2) as pool:
        for al in a.allocs.split(","):
            h, l = map(int, al.split(":"))
            r = measure(a.base, over, h, l, range(a.seeds), a.sim, pool)
            print(
                al,
                " ".join(f"{k}: own {v[0]} chg {v[1]} (n{v[2]}) margin {v[3]:+.2f}" for k, v in r.items()),
                flush=True,
            )
