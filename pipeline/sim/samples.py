"""Regenerate the bundled sample sessions: ``python -m pipeline.sim.samples [--out DIR] [--only NAME ...]``.

Every sample is rendered from its bundled scene with a fixed seed and length, so the command
reproduces ``sample_sessions/`` byte for byte.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.sim.scenes import load_scene
from pipeline.sim.session import simulate_session

REPO = Path(__file__).resolve().parents[2]

# (folder / scene name, seconds, seed)
SAMPLES: tuple[tuple[str, float, int], ...] = (
    ("lab", 120.0, 1),
    ("corridor", 60.0, 2),
    ("crowd", 60.0, 3),
    ("stop_and_go", 60.0, 4),
    ("ucy_zara", 60.0, 5),  # real motion replayed (scene ucy_zara: a window of crowds_zara03)
)


def regenerate(out: Path, only: list[str] | None = None) -> None:
    """Render every sample (or those in ``only``) into ``out/<name>``."""
    for name, seconds, seed in SAMPLES:
        if only and name not in only:
            continue
        meta = simulate_session(load_scene(name), seconds, seed, out / name)
        print(f"{out / name}: {meta['frames']} frames, {100 * meta['visible_share']:.1f} % visible", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.sim.samples", description=__doc__)
    ap.add_argument("--out", default=str(REPO / "sample_sessions"))
    ap.add_argument("--only", nargs="*", default=None)
    args = ap.parse_args(argv)
    regenerate(Path(args.out), args.only)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
