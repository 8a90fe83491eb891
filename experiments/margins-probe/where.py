"""Where avoidances happen, on own and change legs, for a fixed allocation (alpha 0)."""

import sys
import tempfile
from collections import Counter

sys.path.insert(0, "experiments/margins-probe")
from probe import scenario_from
from alloc import overrides, tables
from robot_agent import agent as agent_mod
from robot_agent.node import AgentOptions
from tools.run.inproc import run_inproc
from pathlib import Path

base = "world/scenarios/block-1.85.toml"
over = {"learning.alpha": 0.0, **overrides(sys.argv[2:])}
h, l = map(int, sys.argv[1].split(":"))
scn = scenario_from(base, over)
d = tempfile.mkdtemp()
robots, home = tables(scn, h, l, d)
circ = {b.id: b.circuit for b in scn.beacons}
log = Counter()
legs = Counter()
orig = agent_mod.Agent._count_avoidance
last_circuit = {}


def counting(self, obs):
    before = self.tally.avoidances
    orig(self, obs)
    if obs.arrival is not None:
        last_circuit[self.robot_id] = int(obs.arrival[1])
        kind = "own" if circ[self.action.beacon_id] == last_circuit[self.robot_id] else "chg"
        legs[(home[self.robot_id], kind, self.action.role)] += 1
    if self.tally.avoidances > before and self.robot_id in last_circuit:
        x, y, _ = obs.pose
        region = "W end" if x < 1.5 else "E end" if x > 10.5 else ("N corr" if y > 4 else "S corr")
        kind = "own" if circ[self.action.beacon_id] == last_circuit[self.robot_id] else "chg"
        log[(home[self.robot_id], kind, self.action.role, region)] += 1


agent_mod.Agent._count_avoidance = counting
opts = [AgentOptions(robot_id=r, controller="vc", seed=3, qtable=Path(d) / f"{r}.json") for r in robots]
seen_arr = Counter()


def on_message(key, msg):
    if key.endswith("/status") and msg.robot_id in last_circuit:
        pass


run_inproc(scn, opts, 3, 3600, on_message=on_message)
regions = ["W end", "N corr", "S corr", "E end"]
for key in sorted(legs):
    n = legs[key]
    print(
        key,
        "legs",
        n,
        " ".join(f"{r}: {log[key + (r,)] / n:.2f}" for r in regions),
        f"total {sum(log[key + (r,)] for r in regions) / n:.2f}",
    )
