"""Zenoh alone: a subscriber declared again on a session under a flood loses samples, and says "resource not found".

Usage: python late_subscriber_repro.py [--mode peer|client] [--rounds N] [--listen S] [--port P]. A router process
puts numbered samples on demo/robot/{r0,r1,r2}/obs as fast as it can (BLOCK, reliable). A second process opens one
session in --mode, then N times declares a subscriber on demo/robot/*/obs, listens S seconds and undeclares it. For
each round it counts the samples missing after the round's first one, and it sorts Zenoh's "Remote resource K not
found" errors by K: the session gives each declaration's prefix the next id (1, 2, ...), so K is round K-1's. Needs
only eclipse-zenoh.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import threading
import time

KEYS = [f"demo/robot/r{i}/obs" for i in range(3)]


def config(mode: str, endpoint: str, listen: bool):
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([endpoint] if listen else []))
    conf.insert_json5("connect/endpoints", json.dumps([] if listen else [endpoint]))
    return conf


def router(endpoint: str) -> None:
    """Put numbered samples on KEYS until stdin closes."""
    import zenoh

    zenoh.init_log_from_env_or("error")
    with zenoh.open(config("router", endpoint, listen=True)) as session:
        pubs = [session.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK) for k in KEYS]
        stop = threading.Event()
        threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
        print("ready", flush=True)
        n = 0
        while not stop.is_set():
            for pub in pubs:
                pub.put(n.to_bytes(8, "little"))
            n += 1


def subscriber(mode: str, endpoint: str, rounds: int, listen: float) -> None:
    """Declare, listen, undeclare, `rounds` times on one session; a ROUND line each, Zenoh's errors between."""
    import zenoh

    zenoh.init_log_from_env_or("error")
    with zenoh.open(config(mode, endpoint, listen=False)) as session:
        for round_ in range(rounds):
            got: dict[str, list[int]] = {}
            lock = threading.Lock()

            def on_sample(sample, got=got, lock=lock):
                n = int.from_bytes(sample.payload.to_bytes(), "little")
                with lock:
                    got.setdefault(str(sample.key_expr), []).append(n)
            print(f"ROUND {round_} declare", flush=True)
            sub = session.declare_subscriber("demo/robot/*/obs", on_sample)
            time.sleep(listen)
            print(f"ROUND {round_} undeclare", flush=True)
            sub.undeclare()
            with lock:
                lost = sum(b - a - 1 for seq in got.values() for a, b in zip(seq, seq[1:]) if b != a + 1)
                print(f"ROUND {round_} samples={sum(map(len, got.values()))} lost_after_first={lost}", flush=True)


def report(out: str) -> dict:
    """Rounds that lost samples after their first, and whose prefix id each error named."""
    result = {"rounds": 0, "samples": 0, "rounds_that_lost": 0, "lost_after_first": 0,
              "errors_naming_an_undeclared_prefix": 0, "errors_naming_the_live_prefix": 0}
    round_, declared = -1, False
    for line in out.splitlines():
        if m := re.match(r"ROUND (\d+) (declare|undeclare)$", line):
            round_, declared = int(m.group(1)), m.group(2) == "declare"
        elif m := re.match(r"ROUND \d+ samples=(\d+) lost_after_first=(\d+)", line):
            result["rounds"] += 1
            result["samples"] += int(m.group(1))
            result["lost_after_first"] += int(m.group(2))
            result["rounds_that_lost"] += int(m.group(2)) > 0
        elif m := re.search(r"Remote resource (\d+) not found", line):
            live = declared and int(m.group(1)) == round_ + 1
            result["errors_naming_the_live_prefix" if live else "errors_naming_an_undeclared_prefix"] += 1
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", choices=("peer", "client"), default="peer")
    parser.add_argument("--rounds", type=int, default=150)
    parser.add_argument("--listen", type=float, default=0.05, help="seconds each subscriber listens")
    parser.add_argument("--port", type=int, default=17447)
    args = parser.parse_args()
    endpoint = f"tcp/127.0.0.1:{args.port}"
    me = [sys.executable, os.path.abspath(__file__)]
    pub = subprocess.Popen([*me, "_router", endpoint], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        if pub.stdout.readline().strip() != "ready":
            raise SystemExit("the router did not start")
        out = subprocess.run([*me, "_subscriber", args.mode, endpoint, str(args.rounds), str(args.listen)],
                             capture_output=True, text=True, timeout=600).stdout
    finally:
        pub.stdin.close()
        pub.wait(30)
    print(json.dumps({"mode": args.mode, **report(out)}))
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["_router"]:
        router(sys.argv[2])
    elif sys.argv[1:2] == ["_subscriber"]:
        subscriber(sys.argv[2], sys.argv[3], int(sys.argv[4]), float(sys.argv[5]))
    else:
        sys.exit(main())
