"""Command line: ``python -m pipeline <command> ...``.

Each command lives in the module that owns it and registers itself through ``register(sub)``;
this file only assembles them.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from pydantic import ValidationError

from pipeline.config import describe_validation

# Modules that contribute sub-commands (each defines ``register(subparsers)``; the handler is
# stored as ``func`` on the parsed namespace and returns an exit code).
COMMAND_MODULES: tuple[str, ...] = (
    "pipeline.detect.cli",
    "pipeline.sim.cli",
    "pipeline.track.cli",
    "pipeline.predict.cli",
    "pipeline.bench",
    "pipeline.tune.cli",
    "pipeline.batch",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m pipeline",
        description="EchoTrack pipeline: detect, track and predict pedestrians in ultrasonic frames.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        module = importlib.import_module(name)
        module.register(sub)
    return parser


def exit_code_of(run: Callable[[], int | None]) -> int:
    """Run a command's body and return its exit code; invalid parameters or bad input (the
    messages name the file, field or value) become a one-line ``error: ...`` on stderr and
    exit code 2 instead of a traceback."""
    try:
        return int(run() or 0)
    except ValidationError as exc:
        print(f"error: invalid parameters: {describe_validation(exc)}", file=sys.stderr)
        return 2
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the command. Frame conversions (colour or 16-bit PNGs) are
    reported as one ``note: ...`` line per kind on stderr at the end, not one warning a frame."""
    from pipeline.frames import conversion_notes

    parser = build_parser()
    args = parser.parse_args(argv)
    with conversion_notes():
        return exit_code_of(lambda: args.func(args))
