"""Entry point of the ``sensorimotor`` command.

Each sub-command lives in its own module of this package and exposes
``register(subparsers)``; that function adds its parser and sets ``func`` (called
with the parsed namespace, returning an exit code). Adding a command means adding
a module and one line to :data:`COMMAND_MODULES`.

Errors the user can fix end the command with one line on stderr and exit status 2
(:mod:`.user_errors`); anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from pydantic import ValidationError

from sensorimotor import __version__
from sensorimotor.errors import SensorimotorError
from sensorimotor_services.cli.user_errors import user_error

COMMAND_MODULES = (
    "sensorimotor_services.cli.demo",
    "sensorimotor_services.cli.bench",
    "sensorimotor_services.cli.reproduce",
    "sensorimotor_services.cli.up",
    "sensorimotor_services.cli.serve",
    "sensorimotor_services.cli.record",
    "sensorimotor_services.cli.recordings",
    "sensorimotor_services.cli.replay",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sensorimotor",
        description=(
            "Learned perception-action mappings: PSOM associative memory, LLM networks "
            "and neural zooming, served over Zenoh and HTTP, recorded to MCAP."
        ),
        epilog="Run 'sensorimotor COMMAND --help' for the options of one command.",
    )
    parser.add_argument("--version", action="version", version=f"sensorimotor {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # `... | head` closed our output: not an error of ours
        return _output_closed()
    except (SensorimotorError, ModuleNotFoundError, ValidationError, OSError) as exc:
        message = user_error(exc, args)
        if message is None:
            raise
        print(f"sensorimotor: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


def _output_closed() -> int:
    """Point stdout at /dev/null so the interpreter's final flush does not fail again
    (the recipe of Python's signal documentation); exit 1 as on any EPIPE."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    return 1


if __name__ == "__main__":
    sys.exit(main())
