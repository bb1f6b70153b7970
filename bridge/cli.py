"""The ``gaze-inspect`` command line: one subcommand a module, each with ``register(subparsers)``.

Subcommand modules only define arguments at import time; heavy imports (Zenoh, MAVSDK) happen
inside the function that runs the command, so ``--help`` stays instant.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# One line a subcommand, in the order --help lists them.
COMMAND_MODULES = [
    "bridge.commands.demo",
    "bridge.commands.run",
    "bridge.commands.replay",
    "bridge.commands.monitor",
    "bridge.commands.headset_sim",
    "bridge.commands.hl2_relay",
    "bridge.commands.fake_autopilot",
    "bridge.commands.register",
    "bridge.commands.report",
    "bridge.commands.evaluate",
    "bridge.commands.keygen",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gaze-inspect",
        description="Steer an inspection drone with your eyes: HoloLens 2 gaze over Zenoh, "
        "fixations and attention, defect estimates and camera poses, PX4 missions over MAVLink.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("gaze-inspect")
    except PackageNotFoundError:
        return "0+unknown"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
