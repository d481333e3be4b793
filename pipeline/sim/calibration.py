"""Summary statistics of frames used to calibrate the simulator against the real frames.

All statistics work on 8-bit (H, W) frames in the sensor's Cartesian layout.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from pipeline.config import SensorConfig
from pipeline.geometry import m_to_px

HIST_QUANTILES: tuple[int, ...] = (10, 25, 50, 75, 90)


def nonzero_share(img: NDArray[np.uint8]) -> float:
    """Share of pixels with a value above 0 (0..1)."""
    return float(np.count_nonzero(img)) / float(img.size)


def nonzero_quantiles(img: NDArray[np.uint8]) -> dict[int, float]:
    """Percentiles (``HIST_QUANTILES``) of the values of the non-zero pixels (0..255)."""
    vals = img[img > 0].astype(np.float64)
    if vals.size == 0:
        return {q: 0.0 for q in HIST_QUANTILES}
    return {q: float(np.percentile(vals, q)) for q in HIST_QUANTILES}


def to_polar(
    img: NDArray[np.uint8],
    sensor: SensorConfig,
    r_min: float = 1.0,
    r_max: float = 4.5,
    dr: float = 0.02,
    dtheta_deg: float = 0.25,
) -> tuple[NDArray[np.uint8], NDArray[np.float64], NDArray[np.float64]]:
    """Resample a Cartesian frame onto a (range, azimuth) grid (nearest pixel; 0 outside).

    Returns the polar image of shape (n_r, n_theta), the ranges (m) and azimuths (deg).
    """
    rs = np.arange(r_min, r_max + 1e-9, dr)
    th = np.arange(-89.0, 89.0 + 1e-9, dtheta_deg)
    tt = np.deg2rad(th)
    x = rs[:, None] * np.sin(tt)[None, :]
    y = rs[:, None] * np.cos(tt)[None, :]
    rows, cols = m_to_px(x, y, sensor)
    out = cv2.remap(
        img,
        cols.astype(np.float32),
        rows.astype(np.float32),
        interpolation=cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    return np.asarray(out, dtype=np.uint8), rs, th


def arc_widths_deg(
    img: NDArray[np.uint8],
    sensor: SensorConfig,
    gap_deg: float = 2.0,
    min_width_deg: float = 1.0,
) -> NDArray[np.float64]:
    """Angular widths (deg) of runs of non-zero pixels along constant-range circles.

    Each range circle (every 2 cm from 1.0 to 4.5 m) is scanned in azimuth; runs separated by
    gaps of at most ``gap_deg`` (fringes) are joined; runs narrower than ``min_width_deg`` are
    dropped. Returns the widths of all runs of all circles.
    """
    pol, _rs, th = to_polar(img, sensor)
    step = float(th[1] - th[0])
    on = (pol > 0).astype(np.uint8)
    k = max(1, int(math.ceil(gap_deg / step)))
    kernel = np.ones((1, k + 1), np.uint8)
    closed = cv2.morphologyEx(on, cv2.MORPH_CLOSE, kernel)
    # outside the imaged region the polar grid is 0 anyway (black)
    widths: list[float] = []
    for row in closed:
        d = np.diff(np.concatenate(([0], row.astype(np.int8), [0])))
        starts = np.flatnonzero(d == 1)
        ends = np.flatnonzero(d == -1)
        w = (ends - starts) * step
        widths.extend(float(v) for v in w if v >= min_width_deg)
    return np.asarray(widths, dtype=np.float64)


def frame_stats(img: NDArray[np.uint8], sensor: SensorConfig) -> dict[str, float]:
    """The calibration statistics of one frame (see docs/simulator.md)."""
    q = nonzero_quantiles(img)
    w = arc_widths_deg(img, sensor)
    out: dict[str, float] = {"nonzero_share": nonzero_share(img)}
    out.update({f"p{k}": v for k, v in q.items()})
    out["arc_width_median_deg"] = float(np.median(w)) if w.size else 0.0
    out["arc_width_p90_deg"] = float(np.percentile(w, 90)) if w.size else 0.0
    return out


def mean_stats(frames: list[NDArray[np.uint8]], sensor: SensorConfig) -> dict[str, float]:
    """Mean of `frame_stats` over frames."""
    all_stats = [frame_stats(f, sensor) for f in frames]
    return {k: float(np.mean([s[k] for s in all_stats])) for k in all_stats[0]}


def calibration_table(real_dir: str, frames: int = 24, step_s: float = 5.0, seed: int = 1) -> list[tuple[str, float, float]]:
    """(statistic, real mean, rendered lab mean) rows; rendered as in tests/sim/test_calibration.py."""
    from pipeline.frames import decode_png
    from pipeline.sim.scenes import load_scene
    from pipeline.sim.session import SceneSimulator

    sensor = SensorConfig.model_validate({})
    d = Path(real_dir)
    if not d.is_dir():
        raise ValueError(f"{d}: no such directory (expected the folder of real sensor PNG frames)")
    paths = sorted(d.glob("*.png"))
    if not paths:
        raise ValueError(f"{d}: no .png files (expected real sensor frames)")
    real = [decode_png(p.read_bytes(), str(p), sensor) for p in paths]
    sim = SceneSimulator(load_scene("lab"), sensor, frames * step_s, np.random.default_rng(seed))
    rendered = [sim.render(i, step_s * i).image for i in range(frames)]
    a, b = mean_stats([np.asarray(r, np.uint8) for r in real], sensor), mean_stats(rendered, sensor)
    return [(k, a[k], b[k]) for k in a]


# the three real frames of the spec (docs/simulator.md): non-zero share 0.107 / 0.095 / 0.067,
# median non-zero value 35-45; a rendered session's medians must fall in these ranges
REAL_SHARE_RANGE: tuple[float, float] = (0.067, 0.107)
REAL_P50_RANGE: tuple[float, float] = (35.0, 45.0)


def look_stats(frames: list[NDArray[np.uint8]]) -> dict[str, float]:
    """How a session looks: median over frames of the non-zero pixel share and of the median
    non-zero value (0..255), with their 10th-90th percentile spread over frames."""
    share = np.array([nonzero_share(f) for f in frames])
    p50 = np.array([nonzero_quantiles(f)[50] for f in frames])
    return {
        "share_median": float(np.median(share)),
        "share_p10": float(np.percentile(share, 10)),
        "share_p90": float(np.percentile(share, 90)),
        "p50_median": float(np.median(p50)),
        "p50_p10": float(np.percentile(p50, 10)),
        "p50_p90": float(np.percentile(p50, 90)),
    }


def render_look(scene_name: str, seconds: float, seed: int, every: int = 1) -> dict[str, float]:
    """`look_stats` of every ``every``-th frame of a session of a bundled scene (not written)."""
    from pipeline.sim.scenes import load_scene
    from pipeline.sim.session import SceneSimulator, frame_count

    sensor = SensorConfig.model_validate({})
    sim = SceneSimulator(load_scene(scene_name), sensor, seconds, np.random.default_rng(seed))
    n = frame_count(seconds, sensor)
    imgs = [sim.render(i, i * sensor.frame_interval).image for i in range(0, n, every)]
    return look_stats(imgs)


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m pipeline.sim.calibration", description="real vs rendered frame statistics")
    ap.add_argument(
        "--real",
        default="../shared/real_frames",
        help="folder of real 600 x 350 sensor PNGs (the three frames of the spec live outside "
        "the repository, in the workspace's shared/real_frames)",
    )
    ap.add_argument("--look", nargs="*", default=None, metavar="SCENE",
                    help="instead: the look of sessions of these scenes (all bundled scenes without names)")
    ap.add_argument("--seconds", type=float, default=60.0, help="session length for --look (s)")
    ap.add_argument("--seed", type=int, default=777, help="seed for --look")
    ap.add_argument("--every", type=int, default=1, help="--look: use every N-th frame")
    args = ap.parse_args(argv)
    if args.look is not None:
        from pipeline.sim.scenes import scene_names

        print(f"| scene ({args.seconds:g} s, seed {args.seed}, every {args.every}. frame) | non-zero share median (p10-p90) | median non-zero value median (p10-p90) |")
        print("|---|---|---|")
        for name in args.look or scene_names():
            lk = render_look(name, args.seconds, args.seed, max(1, args.every))
            print(
                f"| {name} | {lk['share_median']:.3f} ({lk['share_p10']:.3f}-{lk['share_p90']:.3f}) | "
                f"{lk['p50_median']:.1f} ({lk['p50_p10']:.1f}-{lk['p50_p90']:.1f}) |"
            )
        print(f"| real frames (3) | {REAL_SHARE_RANGE[0]:.3f}-{REAL_SHARE_RANGE[1]:.3f} | {REAL_P50_RANGE[0]:.0f}-{REAL_P50_RANGE[1]:.0f} |")
        return 0
    try:
        rows = calibration_table(args.real)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    n = len(list(Path(args.real).glob("*.png")))
    print(f"| statistic | real (mean of {n}) | rendered lab (24 frames) |")
    print("|---|---|---|")
    for k, r, s in rows:
        print(f"| {k} | {r:.3f} | {s:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
