"""A map of the paper's claims over the abstract congestion model's worlds (tools/experiments/congestion.py), on Dask.

Each point is the four phases (20 trials a group by default, the paper's durations) in one CongestionWorld; its
row in the CSV gives every claim's verdict and the numbers that decide them. Points already in the CSV are kept
with --resume. Run from the repository root, e.g.

    .venv/bin/python experiments/congestion-model/map.py --out experiments/congestion-model/map.csv \
        --avoidance-s 1.5 3 4.5 --change-share 0.5 0.75 1 --change-time 1 1.45 --resume
"""
from __future__ import annotations

import argparse
import csv
import itertools
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from dask.distributed import as_completed
from tqdm import tqdm

from tools.cli.args import Parser
from tools.errors import InputError
from tools.experiments.congestion import (PAPER_INTERFERENCE, PAPER_TRAVERSAL_S, CongestionWorld,
                                          run_model_experiment)
from tools.experiments.engine import Engine
from tools.experiments.stats import describe
from world.protocol.scenario import Scenario

CLAIMS = ("6.1-a", "6.1-b", "6.1-c", "6.1-d", "6.2-a", "6.2-b", "6.2-drop", "6.2-rise", "6.2-random", "6.2-static",
          "6.3-a", "6.3-drop", "6.3-random", "6.3-periods", "6.3-vs-6.2", "6.4-a", "6.4-b", "6.4-c", "6.4-drop",
          "6.4-back")
UNSUPPORTED = ("6.4-a", "6.4-c")   # they fail on the paper's own tables (docs/reproduction.md)
PARAMS = ("avoidance_s", "change_share", "change_time", "change_extra", "gamma", "seed", "trials")


def mean(data, exp: str, group: str, state: str | None = None) -> float:
    rows = data[exp][group]
    values = [r["stable"]["state_percent"].get(state, 0.0) if state else r["stable"]["performance_per_min"]
              for r in rows]
    return round(describe(values)["mean"], 3)


def high_rate(results: list[dict]) -> float:
    """Mean deliveries a minute on the high-value circuit over the stable periods (circuit 1 before any swap)."""
    return describe([r["stable"]["deliveries"].get(str(r["high_circuit"]), 0) / (r["stable"]["duration_s"] / 60.0)
                     for r in results])["mean"]


def part_p(claim: dict, part_id: str) -> float | None:
    return next((p["p"] for p in claim.get("parts", []) if p["id"] == part_id), None)


def run_point(point: dict) -> dict:
    world = replace(CongestionWorld(), avoidance_s=point["avoidance_s"], change_share=point["change_share"],
                    change_time=point["change_time"], change_extra=point["change_extra"])
    scenario = Scenario(learning=replace(Scenario().learning, gamma=point["gamma"]))
    out = run_model_experiment(world, trials=point["trials"], seed=point["seed"], scenario=scenario)
    claims = {c["id"]: c for c in out["claims"]}
    d = out["data"]
    row = dict(point)
    row["supported_reproduced"] = sum(claims[c]["verdict"] == "reproduced" for c in CLAIMS if c not in UNSUPPORTED)
    row["reproduced"] = sum(claims[c]["verdict"] == "reproduced" for c in CLAIMS)
    row.update({c: int(claims[c]["verdict"] == "reproduced") for c in CLAIMS})
    row.update({
        # c(h, 3) / c(h, 2): the static groups of 6.3 (3:2) and 6.2 (2:3) on the high-value circuit
        "c3_over_c2": round(high_rate(d["no-vacancy"]["static"]) / high_rate(d["vacancy"]["static"]), 4),
        "A61_3:3": mean(d, "initial", "vc", "3:3"), "A61_4:2": mean(d, "initial", "vc", "4:2"),
        "p61b_4:2": part_p(claims["6.1-b"], "6.1-b/4:2"),
        "A62_3:2": mean(d, "vacancy", "vc", "3:2"), "A62_2:3": mean(d, "vacancy", "vc", "2:3"),
        "p62b": claims["6.2-b"]["p"],
        "A62_perf": mean(d, "vacancy", "vc"), "S62_perf": mean(d, "vacancy", "static"),
        "R62_perf": mean(d, "vacancy", "random"), "p62static": claims["6.2-static"]["p"],
        "A63_3:2": mean(d, "no-vacancy", "vc", "3:2"), "S63_perf": mean(d, "no-vacancy", "static"),
        "A64_3:2": mean(d, "swap", "vc", "3:2"), "A64_perf": mean(d, "swap", "vc"),
    })
    return row


def parse(argv) -> argparse.Namespace:
    ap = Parser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="the CSV table, a row per point")
    ap.add_argument("--avoidance-s", type=float, nargs="+", default=[3.0], help="time an avoidance costs (s)")
    ap.add_argument("--change-share", type=float, nargs="+", default=[1.0],
                    help="share of a change leg's interference met on the destination's circuit")
    ap.add_argument("--change-time", type=float, nargs="+", default=[1.0], help="a change leg's time, in own legs")
    ap.add_argument("--change-extra", type=float, nargs="+", default=[0.0], help="extra avoidances of a change leg")
    ap.add_argument("--gamma", type=float, nargs="+", default=[0.95],
                    help="the learners' discount (the paper's 0.95; other values are diagnostics, not the paper's)")
    ap.add_argument("--seed", type=int, nargs="+", default=[0])
    ap.add_argument("--trials", type=int, default=20, help="per group and phase (the paper's 20)")
    ap.add_argument("--jobs", type=int, default=2, help="local Dask worker processes (without --scheduler)")
    ap.add_argument("--scheduler", help="tcp://HOST:8786 of a running `dask scheduler`")
    ap.add_argument("--resume", action="store_true", help="keep the CSV's rows and run only the missing points")
    ap.add_argument("--figure", type=Path, help="also draw the map (PNG) of the paper's gamma from the CSV's rows, "
                    "and beside it (NAME-claims.png) how often each claim holds at each gamma")
    args = ap.parse_args(argv)
    if args.trials < 2:
        ap.error("--trials must be at least 2 (the claims are t-tests)")
    if not all(0.0 <= x < PAPER_TRAVERSAL_S / PAPER_INTERFERENCE[3] for x in args.avoidance_s):
        ap.error(f"--avoidance-s must be in [0, {PAPER_TRAVERSAL_S / PAPER_INTERFERENCE[3]:g}): a 3:3 leg is "
                 f"{PAPER_TRAVERSAL_S:g} s with {PAPER_INTERFERENCE[3]:g} avoidances")
    if not all(0.0 <= x <= 1.0 for x in args.change_share):
        ap.error("--change-share must be in [0, 1]")
    if not all(x > 0 for x in args.change_time) or not all(x >= 0 for x in args.change_extra):
        ap.error("--change-time must be positive and --change-extra not negative")
    if not all(0.0 <= g < 1.0 for g in args.gamma):
        ap.error("--gamma must be in [0, 1)")
    return args


def main(argv=None) -> int:
    args = parse(argv)
    points = [dict(zip(PARAMS, values)) for values in itertools.product(
        args.avoidance_s, args.change_share, args.change_time, args.change_extra, args.gamma, args.seed, [args.trials])]
    done = []
    if args.resume and args.out.is_file():
        with args.out.open() as f:
            done = list(csv.DictReader(f))
    key = lambda p: tuple(float(p[k]) for k in PARAMS)   # noqa: E731
    have = {key(r) for r in done}
    todo = [p for p in points if key(p) not in have]
    if not todo:
        print(f"{args.out}: all {len(points)} points are there")
        if args.figure:
            draw(done, args.figure)
        return 0
    rows = list(done)
    try:
        with Engine(jobs=args.jobs, scheduler=args.scheduler) as engine:   # the project's one executor: Dask
            client = engine.start()
            futures = client.map(run_point, todo, pure=False)
            for future in tqdm(as_completed(futures, loop=client.loop), total=len(todo), desc="points",
                               unit="point"):
                rows.append(future.result())
                write(args.out, rows)
    except InputError as exc:
        print(f"map.py: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"map.py: interrupted; {len(rows)} points are in {args.out} (run again with --resume)", file=sys.stderr)
        return 130
    if args.figure:
        draw(rows, args.figure)
    return 0


def draw(rows: list[dict], path: Path) -> None:
    """The map (PATH) and how often each claim holds (PATH's stem + "-claims")."""
    plot(rows, path)
    plot_claims(rows, path.with_name(path.stem + "-claims" + path.suffix))


def plot(rows: list[dict], path: Path) -> None:
    """One panel per (change time, change extra): supported claims reproduced over avoidance time x change share,
    each cell marked with which of 6.1-b, 6.2-b and 6.2-static hold (the paper's gamma, seed 0)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [r for r in rows if float(r["gamma"]) == 0.95 and int(float(r["seed"])) == 0]
    panels = sorted({(float(r["change_time"]), float(r["change_extra"])) for r in rows})
    xs = sorted({float(r["change_share"]) for r in rows})
    ys = sorted({float(r["avoidance_s"]) for r in rows})
    ratio = {float(r["avoidance_s"]): float(r["c3_over_c2"]) for r in rows}
    cols = min(2, len(panels))
    nrows = -(-len(panels) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5.2 * cols, 3.9 * nrows), squeeze=False, sharex=True,
                             sharey=True)
    for ax, (time, extra) in zip(axes.flat, panels):
        grid = np.full((len(ys), len(xs)), np.nan)
        for r in rows:
            if (float(r["change_time"]), float(r["change_extra"])) != (time, extra):
                continue
            i, j = ys.index(float(r["avoidance_s"])), xs.index(float(r["change_share"]))
            grid[i, j] = float(r["supported_reproduced"])
            marks = " ".join(m for m, c in (("b", "6.1-b"), ("v", "6.2-b"), ("s", "6.2-static")) if int(float(r[c])))
            ax.text(j, i, f"{int(grid[i, j])}\n{marks}", ha="center", va="center", fontsize=8,
                    color="white" if grid[i, j] < 14 else "black")
        image = ax.imshow(grid, origin="lower", cmap="viridis", vmin=9, vmax=18, aspect="auto")
        extra_text = f", +{extra:g} avoidances" if extra else ""
        ax.set_title(f"a change leg takes {time:g} times an own leg's time{extra_text}", fontsize=9)
    for ax in axes[-1]:
        ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
        ax.set_xlabel("share of a change leg's avoidances\nmet on the destination's circuit", fontsize=8)
    for ax in axes[:, 0]:
        ax.set_yticks(range(len(ys)), [f"{y:g} s\n(c3/c2 {ratio[y]:.2f})" for y in ys], fontsize=8)
        ax.set_ylabel("time an avoidance costs", fontsize=8)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    fig.colorbar(image, ax=axes.ravel().tolist(), label="of the 18 supported claims, reproduced", shrink=0.8)
    fig.suptitle("The paper's learners in the congestion model, 20 trials a group (seed 0)\n"
                 "b: 6.1-b holds, v: 6.2-b holds, s: 6.2-static holds; 6.3-a holds nowhere", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def plot_claims(rows: list[dict], path: Path) -> None:
    """Per supported claim, the share of the points (seed 0) where it holds, one bar per gamma, over the worlds that
    every gamma was run in."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = [r for r in rows if int(float(r["seed"])) == 0]
    gammas = sorted({float(r["gamma"]) for r in rows}, reverse=True)
    world = lambda r: tuple(float(r[k]) for k in PARAMS[:4])   # noqa: E731
    common = set.intersection(*({world(r) for r in rows if float(r["gamma"]) == g} for g in gammas))
    rows = [r for r in rows if world(r) in common]
    claims = [c for c in CLAIMS if c not in UNSUPPORTED]
    fig, ax = plt.subplots(figsize=(7.5, 6.0))
    height = 0.8 / len(gammas)
    for k, gamma in enumerate(gammas):
        at = [r for r in rows if float(r["gamma"]) == gamma]
        held = [100.0 * sum(int(float(r[c])) for r in at) / len(at) for c in claims]
        label = f"gamma {gamma:g}" + (" (the paper's)" if gamma == 0.95 else " (a diagnostic)") + f", {len(at)} points"
        ax.barh(np.arange(len(claims)) + k * height, held, height=height, label=label)
    ax.set_yticks(np.arange(len(claims)) + 0.4 - height / 2, claims)
    ax.invert_yaxis()
    ax.set_xlabel("points of the map where the claim holds (%)")
    ax.set_xlim(0, 100)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), fontsize=8, ncol=1)
    ax.set_title(f"The congestion model: where each of the 18 supported claims holds\n({len(common)} worlds, "
                 "each at every gamma; 20 trials a group, seed 0)", fontsize=10)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def write(path: Path, rows: list[dict]) -> None:
    rows = sorted(rows, key=lambda r: tuple(float(r[k]) for k in PARAMS))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(path)


if __name__ == "__main__":
    sys.exit(main())
