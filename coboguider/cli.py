"""The ``coboguider`` command line."""

from __future__ import annotations

import argparse
import logging
import sys


def _bench(args: argparse.Namespace) -> int:
    from coboguider.bench import format_report, run_bench

    print(format_report(run_bench(n=args.samples, seed=args.seed)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="coboguider", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    commands = parser.add_subparsers(dest="command", required=True)
    bench = commands.add_parser("bench", help="time the monitor step against its baselines")
    bench.add_argument("--samples", type=int, default=5000, help="random samples per variant")
    bench.add_argument("--seed", type=int, default=0)
    bench.set_defaults(func=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
