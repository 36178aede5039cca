"""The ``phirl`` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from phirl_gym.errors import PhirlError


def _demo(args: argparse.Namespace) -> int:
    from phirl_gym.demo import run_core_demo

    run_core_demo(rounds=args.rounds, seed=args.seed)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every ``phirl`` subcommand."""
    parser = argparse.ArgumentParser(prog="phirl", description="PHIRL: progress-shaped adversarial IRL.")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="run the main pipeline on its built-in default")
    demo.add_argument("--rounds", type=int, default=300, help="trainer rounds")
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(handler=_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``phirl`` console script; errors become one line on stderr and exit code 2."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args))
    except (PhirlError, OSError) as err:
        print(f"phirl {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"phirl {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
