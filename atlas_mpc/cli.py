"""Command-line interface: argument parsing only; each subcommand calls one library function."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from atlas_mpc import __version__
from atlas_mpc.errors import AtlasMpcError


def _cmd_inspect(args: argparse.Namespace) -> int:
    from atlas_mpc.config import load_config
    from atlas_mpc.inspect import format_summary, platform_summary

    summary = platform_summary(load_config(args.config))
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``atlas-mpc`` argument parser."""
    parser = argparse.ArgumentParser(
        prog="atlas-mpc", description="Model-predictive motion cueing for the Atlas sphere."
    )
    parser.add_argument("--version", action="version", version=f"atlas_mpc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("inspect", help="print platform parameters and derived quantities")
    p.add_argument("--config", metavar="FILE", help="TOML configuration file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_inspect)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``atlas-mpc`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except AtlasMpcError as exc:
        print(f"atlas-mpc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("atlas-mpc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
