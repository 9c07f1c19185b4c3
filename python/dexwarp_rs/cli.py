"""The ``dexwarp`` command. Each tool module contributes one subcommand through ``register(subparsers)``."""

from __future__ import annotations

import argparse
import importlib
import sys

# Tool modules, in the order their subcommands are listed by --help.
TOOL_MODULES: tuple[str, ...] = (
    "train", "evaluate", "encoder", "replay", "demo", "crosscheck", "render",
)


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="dexwarp",
        description="Learn dexterous grasp motions by warping one demonstration (LinkerHand O6, rapier engine).",
    )
    parser.add_argument("--version", action="version", version=f"dexwarp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in TOOL_MODULES:
        importlib.import_module(f"dexwarp_rs.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 0
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
