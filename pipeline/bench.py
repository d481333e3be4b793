"""``python -m pipeline bench``: figures for the README (not timed tests).

Each stage package contributes a section through a ``bench(args) -> dict`` function listed in
``SECTIONS``; this module runs them, merges their figures and prints a table or one JSON object.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from typing import Any

# (section name, module, function). Each function takes the parsed args and returns a dict of
# figures (numbers or nested dicts); top-level keys are merged into the JSON output.
SECTIONS: tuple[tuple[str, str, str], ...] = (
    ("frontend", "pipeline.detect.bench", "bench"),
    ("tracking", "pipeline.track.bench", "bench"),
    ("prediction", "pipeline.predict.bench", "bench"),
    ("simulator", "pipeline.sim.bench", "bench"),
    ("app", "app.bench", "bench"),
)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("bench", help="run the benchmarks and print figures")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--frames", type=int, default=480, help="frames in the benchmark session")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument(
        "--only", nargs="*", default=None, choices=[s for s, _, _ in SECTIONS], metavar="SECTION",
        help="sections to run (default: all): " + ", ".join(s for s, _, _ in SECTIONS),
    )
    p.add_argument(
        "--params", default=None,
        help="root params JSON for the tracking section's per-session table and its tracker "
        "timing (e.g. pipeline/profiles/tracking_tuned.json); default: the package defaults",
    )
    p.add_argument(
        "--sessions", nargs="*", default=None,
        help="sessions (folders with ground_truth.csv) scored by the tracking section; "
        "default: sample_sessions/*",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    figures: dict[str, Any] = {}
    for name, module_name, func_name in SECTIONS:
        if args.only and name not in args.only:
            continue
        module = importlib.import_module(module_name)
        result = getattr(module, func_name)(args)
        figures.update(result)
        if not args.json:
            print(f"== {name} ==", file=sys.stderr)
            for k, v in result.items():
                print(f"  {k}: {v}", file=sys.stderr)
    if args.json:
        print(json.dumps(figures, indent=None, sort_keys=True))
    return 0
