"""`python -m tools.cli.security DIR --ids r0,r1,...`: a secure deployment's configs, as `run --secure` makes them."""
from __future__ import annotations

import sys
from pathlib import Path

from tools.cli.args import Parser, namespace, positive_int, robot_ids
from tools.run.certs import VALID_DAYS
from tools.run.security import write_secure_run
from world import protocol as wire


def main(argv: list[str] | None = None) -> int:
    """`python -m tools.cli.security DIR --ids r0,r1,...`: a secure deployment's configs, as `run --secure` makes
    them."""
    parser = Parser(prog="python -m tools.cli.security", description=main.__doc__)
    parser.add_argument("directory", type=Path, help="where to write; the files land in DIRECTORY/secure")
    parser.add_argument("--ids", type=robot_ids, required=True, help="the robot ids, e.g. r0,r1,r2,r3,r4,r5")
    parser.add_argument("--namespace", type=namespace, default=wire.DEFAULT_NAMESPACE)
    parser.add_argument("--world-host", action="append", default=[], metavar="HOST",
                        help="a name or address clients reach the world at (repeat); its certificate names these and "
                             "loopback")
    parser.add_argument("--days", type=positive_int, default=VALID_DAYS,
                        help="how long the certificates are valid (default: %(default)s)")
    args = parser.parse_args(argv)
    if not args.directory.is_dir():
        parser.error(f"{args.directory}: no such directory")
    secure = write_secure_run(args.directory, wire.Keys(args.namespace), args.ids, world_hosts=args.world_host,
                              days=args.days)
    print(f"wrote {secure.world_config} (the world's), the CA and certificates, and one login per client in "
          f"{secure.directory}",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
