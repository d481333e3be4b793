"""Real pedestrian motion as predictor data: UCY recordings -> sensor-like track tables.

The UCY files (``datasets/ucy/*.txt``: ``frame id x y``, 2.5 Hz, metres, a ~15 x 14 m scene)
hold real walking: people speed up, slow down, curve, stop and start. This module turns them
into what the sensor's tracker would report about such people:

1. **Split** (:func:`split_people`): per file, the people whose rows all lie in the first
   ``1 - val_frac`` of the file's time are training, those entirely in the last ``val_frac``
   are validation, and the few who straddle the boundary are dropped, so a person's rows
   never appear in two splits (split by person and by time).
2. **Resample** (:func:`resample`): each person's path is a Catmull-Rom cubic through the
   2.5 Hz annotations, sampled at the frame times of a sensor running at ``rate_hz`` (4 Hz
   by default, other rates drawn per window) with per-frame timing jitter.
3. **Window** (:func:`make_windows`): a stretch of a path is rotated by a random angle,
   reflected with probability 1/2 and shifted so a random point of it lands at a random point
   of the sensor's field of view (x -3..3 m, y 0.1..3.6 m); the frames outside the field of
   view are cut, and each in-view run is one track. Tracks start with no history, so their
   first 1-4 rows (track starts) are part of the data; a run is also broken in two with
   probability ``p_break`` (a re-acquired track).
4. **Degrade** (:func:`degrade`): Gaussian centroid noise with a per-track std drawn from
   ``noise_m`` per axis, dropped frames (a per-track rate drawn from ``drop``; a dropped frame
   is a time gap, as when the detector misses a person).

Labels ``x_1s, y_1s`` are the person's *true* (noise-free) position 1 s after the row's time,
when the path stays observed that long; rows without one are unlabelled. All randomness comes
from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pipeline.predict.dataset import TrackDataError, TrackTable, table_from_arrays

FloatArray = NDArray[np.float64]

UCY_DIR = Path("datasets/ucy")
UCY_FILES = ("crowds_zara03.txt", "students001.txt")
UCY_FPS = 2.5  # annotation rate of the files (frame numbers step by 10 at 25 fps)
FOV_X = (-3.0, 3.0)
FOV_Y = (0.1, 3.6)


@dataclass(frozen=True)
class Person:
    """One person's annotated path: t (K,) s (strictly increasing), x, y (K,) m."""

    key: str
    t: FloatArray
    x: FloatArray
    y: FloatArray


@dataclass(frozen=True)
class WindowConfig:
    """How tracks are cut from real paths and degraded (see the module docstring).

    rate_hz: frame rates drawn per track (uniformly from the tuple); jitter_s: std of each
    frame interval's deviation (s); noise_m: (lo, hi) per-axis centroid noise std (m), drawn
    uniformly per track; drop: (lo, hi) share of dropped frames, drawn per track; p_break:
    chance that a run is broken into two tracks; window_s: the stretch of path per window (s);
    windows_per_10s: windows cut per 10 s of a person's path; min_rows: shortest track kept.
    """

    rate_hz: tuple[float, ...] = (4.0,)
    jitter_s: float = 0.0
    noise_m: tuple[float, float] = (0.0, 0.0)
    drop: tuple[float, float] = (0.0, 0.0)
    p_break: float = 0.0
    window_s: float = 20.0
    windows_per_10s: float = 1.0
    min_rows: int = 4


# the training augmentation of the issue: every sensor degradation, varied per track
TRAIN_CONFIG = WindowConfig(
    rate_hz=(4.0, 4.0, 3.0, 3.5, 4.5, 5.0), jitter_s=0.02, noise_m=(0.0, 0.15),
    drop=(0.1, 0.3), p_break=0.3, windows_per_10s=2.0,
)
# the validation conditions of the evaluation table (4 Hz, same windows, one degradation each)
VAL_CONDITIONS: Mapping[str, WindowConfig] = {
    "clean": WindowConfig(),
    "noise 0.05 m": WindowConfig(noise_m=(0.05, 0.05)),
    "noise 0.10 m": WindowConfig(noise_m=(0.10, 0.10)),
    "noise 0.15 m": WindowConfig(noise_m=(0.15, 0.15)),
    "20 % dropped, noise 0.10 m": WindowConfig(noise_m=(0.10, 0.10), drop=(0.2, 0.2)),
}


def read_ucy(path: str | Path) -> list[Person]:
    """People of one UCY file (``frame id x y`` per line, whitespace separated).

    Frames are converted to seconds at 2.5 Hz relative to the file's first frame (frame
    numbers step by 10, or by 1 in some copies: the step is taken from the data). A
    `TrackDataError` names the file, line and field of a malformed row.
    """
    p = Path(path)
    if not p.is_file():
        raise TrackDataError(f"{p}: no such UCY file (expected 'frame id x y' rows)")
    rows: list[tuple[float, float, float, float]] = []
    with open(p, encoding="utf-8") as fh:
        for ln, line in enumerate(fh, start=1):
            parts = line.split()
            if not parts:
                continue
            if len(parts) != 4:
                raise TrackDataError(f"{p}:{ln}: {len(parts)} fields, expected 4 (frame id x y)")
            vals = []
            for name, text in zip(("frame", "id", "x", "y"), parts, strict=True):
                try:
                    v = float(text)
                except ValueError:
                    raise TrackDataError(f"{p}:{ln}: {name} {text!r} is not a number") from None
                if not np.isfinite(v):
                    raise TrackDataError(f"{p}:{ln}: {name} {text!r} is not finite")
                vals.append(v)
            rows.append((vals[0], vals[1], vals[2], vals[3]))
    if not rows:
        raise TrackDataError(f"{p}: no rows (expected 'frame id x y' rows)")
    a = np.array(rows)
    frames = np.unique(a[:, 0])
    step = float(np.median(np.diff(frames))) if frames.shape[0] > 1 else 1.0
    t_all = (a[:, 0] - frames[0]) / step / UCY_FPS
    out = []
    for pid in np.unique(a[:, 1]):
        k = np.flatnonzero(a[:, 1] == pid)
        k = k[np.argsort(t_all[k], kind="stable")]
        t = t_all[k]
        if t.shape[0] > 1 and not (np.diff(t) > 0).all():
            raise TrackDataError(f"{p}: id {pid:g} has two rows at one frame")
        out.append(Person(f"{p.stem}:{pid:g}", t, a[k, 2], a[k, 3]))
    return out


def split_people(people: Sequence[Person], val_frac: float = 0.2) -> tuple[list[Person], list[Person]]:
    """(train, val): people entirely before / after the time ``1 - val_frac`` of the way
    through the recording; people straddling it are in neither."""
    if not 0.0 < val_frac < 1.0:
        raise ValueError(f"val_frac {val_frac}: expected a share in (0, 1)")
    t0 = min(float(p.t[0]) for p in people)
    t1 = max(float(p.t[-1]) for p in people)
    cut = t0 + (1.0 - val_frac) * (t1 - t0)
    train = [p for p in people if p.t[-1] < cut]
    val = [p for p in people if p.t[0] >= cut]
    return train, val


def load_split(
    root: str | Path = UCY_DIR, files: Sequence[str] = UCY_FILES, val_frac: float = 0.2
) -> tuple[list[Person], list[Person]]:
    """Train and validation people of every UCY file under ``root`` (split per file)."""
    train: list[Person] = []
    val: list[Person] = []
    for f in files:
        a, b = split_people(read_ucy(Path(root) / f), val_frac)
        train += a
        val += b
    return train, val


def resample(p: Person, times: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Catmull-Rom cubic through the person's annotations, at ``times`` (s, inside
    [t_0, t_K]) -> x, y (m). With two rows the path is a straight line."""
    t, x, y = p.t, p.x, p.y
    k = t.shape[0]
    if k < 2:
        return np.full(times.shape, x[0]), np.full(times.shape, y[0])
    i = np.clip(np.searchsorted(t, times, side="right") - 1, 0, k - 2)
    h = t[i + 1] - t[i]
    s = (times - t[i]) / h

    def slope(v: FloatArray) -> FloatArray:
        m = np.empty(k)
        m[1:-1] = (v[2:] - v[:-2]) / (t[2:] - t[:-2])
        m[0] = (v[1] - v[0]) / (t[1] - t[0])
        m[-1] = (v[-1] - v[-2]) / (t[-1] - t[-2])
        return m

    s2 = s * s
    s3 = s2 * s
    h00 = 2 * s3 - 3 * s2 + 1
    h10 = s3 - 2 * s2 + s
    h01 = -2 * s3 + 3 * s2
    h11 = s3 - s2
    out = []
    for v in (x, y):
        m = slope(v)
        out.append(h00 * v[i] + h10 * h * m[i] + h01 * v[i + 1] + h11 * h * m[i + 1])
    return out[0], out[1]


def _in_fov(x: FloatArray, y: FloatArray) -> NDArray[np.bool_]:
    return (x >= FOV_X[0]) & (x <= FOV_X[1]) & (y >= FOV_Y[0]) & (y <= FOV_Y[1])


@dataclass(frozen=True)
class CleanTrack:
    """One noise-free track in the field of view: frame times t (L,) s, true x, y (L,) m,
    and its +1 s labels x_1s, y_1s (L,) m (NaN where the track ends sooner)."""

    t: FloatArray
    x: FloatArray
    y: FloatArray
    x_1s: FloatArray
    y_1s: FloatArray


def make_windows(
    people: Sequence[Person], cfg: WindowConfig, rng: np.random.Generator, horizon_s: float = 1.0
) -> list[CleanTrack]:
    """Noise-free tracks cut from the people's paths (steps 2 and 3 of the module docstring)."""
    out: list[CleanTrack] = []
    for p in people:
        dur = float(p.t[-1] - p.t[0])
        if dur < 1.0:
            continue
        n_win = max(1, int(round(cfg.windows_per_10s * dur / 10.0)))
        for _ in range(n_win):
            rate = float(cfg.rate_hz[int(rng.integers(len(cfg.rate_hz)))])
            w = min(cfg.window_s, dur)
            a = float(p.t[0]) + float(rng.uniform(0.0, dur - w))
            n = int(w * rate) + 2
            dt = 1.0 / rate + (rng.normal(0.0, cfg.jitter_s, n) if cfg.jitter_s > 0 else np.zeros(n))
            dt = np.clip(dt, 0.3 / rate, None)
            times = a + np.concatenate([[0.0], np.cumsum(dt[:-1])])
            times = times[times <= a + w]
            if times.shape[0] < cfg.min_rows:
                continue
            x, y = resample(p, times)
            th = float(rng.uniform(0.0, 2.0 * np.pi))
            c, s = np.cos(th), np.sin(th)
            sx = -1.0 if rng.random() < 0.5 else 1.0  # reflection
            j = int(rng.integers(times.shape[0]))
            ox = float(rng.uniform(*FOV_X)) - sx * (c * x[j] - s * y[j])
            oy = float(rng.uniform(*FOV_Y)) - (s * x[j] + c * y[j])

            def place(px: FloatArray, py: FloatArray) -> tuple[FloatArray, FloatArray]:
                return sx * (c * px - s * py) + ox, (s * px + c * py) + oy  # noqa: B023

            xr, yr = place(x, y)
            inside = _in_fov(xr, yr)
            # one track per in-view run
            edges = np.flatnonzero(np.diff(np.concatenate([[0], inside.astype(np.int8), [0]])))
            for r0, r1 in zip(edges[::2], edges[1::2], strict=True):
                pieces = [(int(r0), int(r1))]
                if cfg.p_break > 0 and r1 - r0 >= 2 * cfg.min_rows and rng.random() < cfg.p_break:
                    b = int(rng.integers(r0 + cfg.min_rows, r1 - cfg.min_rows + 1))
                    pieces = [(int(r0), b), (b, int(r1))]
                for q0, q1 in pieces:
                    if q1 - q0 < cfg.min_rows:
                        continue
                    tt = times[q0:q1]
                    lab = tt + horizon_s <= tt[-1] + 1e-9
                    lx, ly = place(*resample(p, np.minimum(tt + horizon_s, p.t[-1])))
                    out.append(
                        CleanTrack(
                            tt - tt[0], xr[q0:q1].copy(), yr[q0:q1].copy(),
                            np.where(lab, lx, np.nan), np.where(lab, ly, np.nan),
                        )
                    )
    return out


def degrade(
    tracks: Sequence[CleanTrack], cfg: WindowConfig, rng: np.random.Generator, id_prefix: str = ""
) -> TrackTable:
    """One table of all tracks with noise and dropped frames (step 4); tracks are laid out
    one after another in time (each id's own time starts at its first frame)."""
    ts, ids, xs, ys, l1x, l1y = [], [], [], [], [], []
    for k, tr in enumerate(tracks):
        n = tr.t.shape[0]
        sig = float(rng.uniform(*cfg.noise_m)) if cfg.noise_m[1] > 0 else 0.0
        keep = np.ones(n, dtype=bool)
        if cfg.drop[1] > 0:
            keep[1:] = rng.random(n - 1) >= float(rng.uniform(*cfg.drop))
        noise = rng.normal(0.0, 1.0, (n, 2)) * sig
        ts.append(tr.t[keep])
        ids += [f"{id_prefix}{k}"] * int(keep.sum())
        xs.append((tr.x + noise[:, 0])[keep])
        ys.append((tr.y + noise[:, 1])[keep])
        l1x.append(tr.x_1s[keep])
        l1y.append(tr.y_1s[keep])
    if not ts:
        raise ValueError("no tracks to degrade (all paths shorter than the window minimum)")
    return table_from_arrays(
        np.concatenate(ts), ids, np.concatenate(xs), np.concatenate(ys),
        targets={"x_1s": np.concatenate(l1x), "y_1s": np.concatenate(l1y)},
    )


def train_table(seed: int = 0, root: str | Path = UCY_DIR, cfg: WindowConfig = TRAIN_CONFIG) -> TrackTable:
    """Augmented training tracks of the training people (seeded)."""
    rng = np.random.default_rng(seed)
    train, _ = load_split(root)
    return degrade(make_windows(train, cfg, rng), cfg, rng, id_prefix="tr")


def condition_tables(people: Sequence[Person], seed: int, windows_per_10s: float = 4.0) -> dict[str, TrackTable]:
    """One table per condition of `VAL_CONDITIONS`: the same 4 Hz windows of ``people``,
    degraded in each condition's way (seeded)."""
    rng = np.random.default_rng(seed)
    clean = make_windows(people, WindowConfig(windows_per_10s=windows_per_10s), rng)
    return {
        name: degrade(clean, cfg, np.random.default_rng([seed, i]), id_prefix="va")
        for i, (name, cfg) in enumerate(VAL_CONDITIONS.items())
    }


def validation_tables(seed: int = 1, root: str | Path = UCY_DIR) -> dict[str, TrackTable]:
    """`condition_tables` of the validation people (the evaluation's real-trajectory rows)."""
    return condition_tables(load_split(root)[1], seed)


def tuning_tables(seed: int = 3, root: str | Path = UCY_DIR) -> dict[str, TrackTable]:
    """`condition_tables` of the *training* people (what the filters are tuned on)."""
    return condition_tables(load_split(root)[0], seed, windows_per_10s=1.0)


def write_table(table: TrackTable, path: str | Path) -> None:
    """A table as a dataset CSV (t,id,x,y,x_1s,y_1s; empty label cells = no label), the
    format `train`, `evaluate-prediction --data` and `predict` read."""
    from pipeline.predict.dataset import write_rows

    lx, ly = table.targets["x_1s"], table.targets["y_1s"]
    f = lambda v: "" if not np.isfinite(v) else f"{v:.4f}"  # noqa: E731
    rows = [["t", "id", "x", "y", "x_1s", "y_1s"]] + [
        [f"{t:.4f}", i, f"{x:.4f}", f"{y:.4f}", f(a), f(b)]
        for t, i, x, y, a, b in zip(table.t.tolist(), table.ids, table.x.tolist(), table.y.tolist(),
                                    lx.tolist(), ly.tolist(), strict=True)
    ]
    write_rows(path, rows)


def main(argv: list[str] | None = None) -> int:
    """``python -m pipeline.predict.realdata --out DIR``: the real-motion training CSV
    (augmented, ``real_train.csv``) and one validation CSV per condition (``real_val_*.csv``).
    Simulated (``simulate-trajectories``) and pipeline-track (``label-tracks``) CSVs have the
    same columns, so they can be joined with these for training."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(description=(main.__doc__ or "").splitlines()[0])
    ap.add_argument("--out", required=True, help="folder to write the CSVs into")
    ap.add_argument("--ucy", default=str(UCY_DIR), help="folder with the UCY files")
    ap.add_argument("--seed", type=int, default=0, help="training augmentation seed (validation: seed 1)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    write_table(train_table(args.seed, args.ucy), out / "real_train.csv")
    for name, tab in validation_tables(1, args.ucy).items():
        slug = name.replace(" % dropped, noise ", "drop_n").replace("noise ", "n").replace(" m", "").replace(".", "")
        write_table(tab, out / f"real_val_{slug}.csv")
    print(f"{out}: real_train.csv and {len(VAL_CONDITIONS)} real_val_*.csv", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
