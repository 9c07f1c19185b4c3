"""The ``dexwarp`` command, the top of the package: it may import from every floor.

Each tool module contributes its subcommands through ``register(subparsers)``. Only the module of the
subcommand being run is imported (torch, MuJoCo and the rest load with the tools that need them); every other
subcommand is listed by name and one-line help from ``COMMANDS``, so ``dexwarp --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__

# The subcommands in the order --help lists them: (name, the module whose register() adds it, one-line help).
# The help must be the module's own (tests/test_layout.py checks that they agree).
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("train", "dexwarp_rs.learn.train", "train the warp policy with one-step PPO"),
    (
        "export-model",
        "dexwarp_rs.learn.train",
        "write a run's checkpoint as a model to ship (weights, config, log; no optimiser state)",
    ),
    ("eval", "dexwarp_rs.learn.evaluate", "evaluate a trained policy (easy / hard track, vs the no-warp baseline)"),
    ("pretrain-encoder", "dexwarp_rs.learn.encoder", "pretrain the PointNet auto-encoder on object clouds"),
    ("replay", "dexwarp_rs.fidelity.replay", "the challenge's demo filter: replay trajectories open-loop"),
    ("pick-demo", "dexwarp_rs.data.pick_demo", "replay candidate demonstrations and keep one the engine verifies"),
    (
        "crosscheck",
        "dexwarp_rs.fidelity.crosscheck",
        "run the same episodes in the rapier engine and in MuJoCo and compare the outcomes",
    ),
    ("render", "dexwarp_rs.render_cmd", "draw one episode of the rapier engine as an animated GIF"),
)


def command_of(argv: list[str]) -> str | None:
    """The subcommand ``argv`` (the arguments after ``dexwarp``) runs: its first word that is not an option,
    when that is a known subcommand (``dexwarp`` itself has options only: --help, --version)."""
    for arg in argv:
        if not arg.startswith("-"):
            return arg if any(arg == name for name, _, _ in COMMANDS) else None
    return None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``dexwarp`` parser: subcommand ``command`` (and the others its module registers) with all its
    options, every other subcommand by name and help only, without importing its module."""
    parser = argparse.ArgumentParser(
        prog="dexwarp",
        description="Learn dexterous grasp motions by warping one demonstration (LinkerHand O6, rapier engine).",
    )
    parser.add_argument("--version", action="version", version=f"dexwarp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    full = next((module for name, module, _ in COMMANDS if name == command), None)
    for name, module, help_text in COMMANDS:
        if name in sub.choices:
            continue  # registered by its module with an earlier subcommand
        if module == full:
            importlib.import_module(module).register(sub)
        else:
            sub.add_parser(name, help=help_text)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(command_of(argv))
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 0
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
