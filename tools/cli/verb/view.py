"""`vchain view`: watch a running simulation live in the Foxglove app, through a Foxglove WebSocket server."""
from __future__ import annotations

import argparse
import sys

from tools.cli.args import UsageError, add_network, positive_float, stop_on_signals
from tools.recording.view import DEFAULT_HOST, DEFAULT_PORT, ServerError, ViewOptions, view
from world.protocol.session import SessionError, resolve_endpoints

HELP = "watch a running simulation live in the Foxglove app (WebSocket bridge)"
DESCRIPTION = (
    "Watch a running simulation live in the Foxglove app. Subscribes to the run's namespace over Zenoh (like "
    "`vchain record`, but writes no file and the world does not wait for it) and serves the Foxglove channels "
    "on a Foxglove WebSocket server: /arena and /scene (foxglove.SceneUpdate: walls, beacons, robots coloured "
    "by the circuit of their last target, grey before their first, with id and behaviour), /robot/<id>/laser "
    "(foxglove.LaserScan), /tf (foxglove.FrameTransforms), /robot/<id>/status (Q-values, cumulative reward, "
    "avoidances, carrying) and /group (h:l state, performance). In Foxglove: Open connection > Foxglove "
    f"WebSocket > ws://HOST:PORT (default ws://{DEFAULT_HOST}:{DEFAULT_PORT}); add a 3D panel (frame 'world') "
    "and Plot panels, e.g. /group.high or /robot/r0/status.cumulative_reward. Stop with Ctrl-C.")


def add_arguments(parser) -> None:
    parser.add_argument("--host", default=DEFAULT_HOST,
                        help="address the WebSocket server binds to; 0.0.0.0 for other machines "
                             "(default: %(default)s)")
    parser.add_argument("--port", type=_port, default=DEFAULT_PORT,
                        help="WebSocket port, 0 for any free one (default: %(default)s)")
    parser.add_argument("--wait", type=positive_float, default=30.0, metavar="SECONDS",
                        help="seconds to wait for the world's Zenoh router (default: %(default)s)")
    add_network(parser)


def _port(text: str) -> int:
    if not text.isdigit() or not 0 <= int(text) <= 65535:
        raise argparse.ArgumentTypeError(f"expected a TCP port 0-65535, got {text!r}")
    return int(text)


def main(args) -> int:
    connect = resolve_endpoints(args.connect, args.zenoh_config, "connect", "client")
    options = ViewOptions(namespace=args.namespace, connect=list(connect), host=args.host, port=args.port,
                          wait_seconds=args.wait, zenoh_config=args.zenoh_config)
    stop = stop_on_signals()

    def on_ready(server) -> None:
        address = f"ws://{args.host}:{server.port}"
        print(f"vchain view: serving {args.namespace}/** from {', '.join(connect)} on {address}; in Foxglove "
              f"open a Foxglove WebSocket connection to {address} (or {server.app_url()}); Ctrl-C stops",
              file=sys.stderr, flush=True)
    try:
        stats = view(options, stop, on_ready)
    except ServerError as exc:
        raise UsageError(str(exc)) from None
    except SessionError as exc:
        raise UsageError(f"no Zenoh router at {', '.join(connect)} after {args.wait:g} s: {exc}") from None
    per_topic = ", ".join(f"{topic} {count}" for topic, count in sorted(stats.published.items()))
    print(f"vchain view: {stats.received} messages from Zenoh, {sum(stats.published.values())} Foxglove messages "
          f"on {len(stats.published)} channels" + (f" ({per_topic})" if per_topic else "")
          + (f", {stats.rejected} not shown" if stats.rejected else ""), file=sys.stderr)
    return 0
