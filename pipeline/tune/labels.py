"""Labels made on one run of a real session, and scoring a new run's tracks against them.

A labels file is a CSV with columns ``t,id,x,y,label`` (seconds, the labelled run's track ID,
metres; label ``pedestrian``, ``noise``, ``unsure`` or empty): one row per track row of the
labelled run, the shape of the dashboard's track export. Only times and positions are used, so
labels keep counting after the params (and so the track IDs) change.

Scoring (`score_labels`; docs/tuning.md gives the formula): every row is put on the session's
frame nearest its time. Per frame, the ``pedestrian`` rows are pseudo ground truth (their IDs
are the pseudo pedestrians), and each ``noise`` row is a disc of ``noise_radius_m`` that is a
noise region from ``noise_window_s`` before to after its time. A new track row within
``radius_m`` of a pseudo pedestrian of its frame is scored against them (match or false
positive, HOTA / IDF1 of `pipeline.metrics.tracking.evaluate`); a row farther from every
pseudo pedestrian is a *noise hit* when it lies in a noise region, else it is not scored (an
area nobody labelled: nothing is known about it). A new ID is a noise ID when at least half of
its scored rows (pedestrian-scored rows plus noise hits) are noise hits; the noise-ID share is
noise IDs / IDs with a scored row.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

LABELS = ("pedestrian", "noise", "unsure", "")
LABEL_COLUMNS = ("t", "id", "x", "y", "label")


@dataclass(frozen=True)
class LabelSet:
    """A labels file read: ``pedestrian`` and ``noise`` rows (columns t, id, x, y; s, m)."""

    source: str
    pedestrian: pd.DataFrame
    noise: pd.DataFrame
    n_rows: int

    @property
    def n_pedestrian_ids(self) -> int:
        return int(self.pedestrian["id"].nunique())

    @property
    def n_noise_ids(self) -> int:
        return int(self.noise["id"].nunique())


def load_labels(path: str | Path) -> LabelSet:
    """Read a labels CSV (columns t,id,x,y,label; other columns are ignored). Errors name the
    file, the line and the value; a file with no ``pedestrian`` and no ``noise`` row is
    refused (it could not score anything)."""
    from pipeline.metrics.tracking import _numeric, _read, _require

    df = _read(path)
    _require(df, LABEL_COLUMNS, path)
    df = _numeric(df, path, ("t", "x", "y"), ())
    df["id"] = pd.factorize(df["id"])[0].astype(np.int64)  # text or numeric IDs: only identity counts
    df["label"] = df["label"].str.strip().str.lower()
    bad = ~df["label"].isin(LABELS)
    if bad.any():
        r = int(np.flatnonzero(bad.to_numpy())[0])
        raise ValueError(
            f"{path}: line {r + 2}: column 'label' is {df['label'].iat[r]!r}; expected one of "
            "pedestrian, noise, unsure or empty"
        )
    cols = ["t", "id", "x", "y"]
    ped = df.loc[df["label"] == "pedestrian", cols].reset_index(drop=True)
    noise = df.loc[df["label"] == "noise", cols].reset_index(drop=True)
    if ped.empty and noise.empty:
        raise ValueError(f"{path}: no row is labelled pedestrian or noise; nothing to score against")
    return LabelSet(str(path), ped, noise, len(df))


def labels_path_for(session: str | Path) -> Path:
    """Where a session's labels are looked for: ``SESSION/labels.csv`` for a folder,
    ``NAME.labels.csv`` beside a zip ``NAME.zip``."""
    s = Path(session)
    return s / "labels.csv" if s.is_dir() else s.with_suffix(".labels.csv")


def nearest_frames(t: NDArray[np.float64], frame_t: NDArray[np.float64]) -> NDArray[np.int64]:
    """Index into ``frame_t`` (sorted frame times, s) of the frame nearest each time in ``t``;
    -1 when that frame is more than half the median frame step away."""
    if frame_t.size == 0:
        return np.full(t.shape, -1, dtype=np.int64)
    k = np.clip(np.searchsorted(frame_t, t), 0, frame_t.size - 1)
    left = np.clip(k - 1, 0, frame_t.size - 1)
    k = np.where(np.abs(t - frame_t[left]) <= np.abs(t - frame_t[k]), left, k)
    step = float(np.median(np.diff(frame_t))) if frame_t.size > 1 else np.inf
    ok = np.abs(frame_t[k] - t) <= step / 2.0 + 1e-6
    return np.where(ok, k, -1).astype(np.int64)


@dataclass(frozen=True)
class LabelScores:
    """A new run scored against labels. hota, idf1: against the pseudo pedestrians; noise_hits:
    track rows in noise regions; noise_ids / scored_ids: IDs mostly in noise regions / IDs
    with a scored row; noise_id_share = noise_ids / scored_ids (0 with none); unscored_rows:
    rows in unlabelled areas; matched_label_rows: labels rows put on a frame of the run."""

    hota: float
    idf1: float
    noise_hits: int
    noise_ids: int
    scored_ids: int
    noise_id_share: float
    unscored_rows: int
    matched_label_rows: int


def score_labels(
    tracks: pd.DataFrame,
    frame_t: NDArray[np.float64],
    labels: LabelSet,
    radius_m: float = 0.5,
    noise_radius_m: float = 0.5,
    noise_window_s: float = 1.0,
) -> LabelScores:
    """Score a run's track rows (columns t, id, x, y) against ``labels`` (module doc).

    frame_t: times (s) of every frame of the session, sorted (the run's frames; labels and
    tracks rows are put on the nearest one). Raises ValueError when fewer than half of the
    labels rows fall on a frame of this session (labels of another recording).
    """
    from pipeline.metrics.tracking import evaluate

    n_lab = len(labels.pedestrian) + len(labels.noise)
    ped_f = nearest_frames(labels.pedestrian["t"].to_numpy(np.float64), frame_t)
    noise_f = nearest_frames(labels.noise["t"].to_numpy(np.float64), frame_t)
    matched = int((ped_f >= 0).sum() + (noise_f >= 0).sum())
    if n_lab and matched * 2 < n_lab:
        raise ValueError(
            f"{labels.source}: only {matched} of {n_lab} pedestrian/noise rows fall on a frame "
            f"of this session (times {frame_t[0] if frame_t.size else 0:.2f}-"
            f"{frame_t[-1] if frame_t.size else 0:.2f} s); labels of another recording?"
        )
    ped = labels.pedestrian.assign(frame=ped_f)
    ped = ped[ped["frame"] >= 0]
    tr = tracks[["t", "id", "x", "y"]].copy()
    tr["frame"] = nearest_frames(tr["t"].to_numpy(np.float64), frame_t)
    tr = tr[tr["frame"] >= 0].reset_index(drop=True)

    # distance of every track row to the nearest pseudo pedestrian of its frame
    near_ped = np.zeros(len(tr), dtype=bool)
    ped_by = {int(f): g[["x", "y"]].to_numpy(np.float64) for f, g in ped.groupby("frame")}
    for f, g in tr.groupby("frame"):
        pts = ped_by.get(int(f))
        if pts is None:
            continue
        xy = g[["x", "y"]].to_numpy(np.float64)
        d = np.sqrt(((xy[:, None, :] - pts[None, :, :]) ** 2).sum(-1))
        near_ped[g.index.to_numpy()] = (d <= radius_m).any(axis=1)

    # noise regions: discs around noise rows, active within the time window
    in_noise = np.zeros(len(tr), dtype=bool)
    if len(labels.noise) and len(tr):
        nz = labels.noise[noise_f >= 0]
        nt = nz["t"].to_numpy(np.float64)
        nxy = nz[["x", "y"]].to_numpy(np.float64)
        order = np.argsort(nt)
        nt, nxy = nt[order], nxy[order]
        tt = tr["t"].to_numpy(np.float64)
        txy = tr[["x", "y"]].to_numpy(np.float64)
        lo = np.searchsorted(nt, tt - noise_window_s - 1e-9, side="left")
        hi = np.searchsorted(nt, tt + noise_window_s + 1e-9, side="right")
        for i in np.flatnonzero((hi > lo) & ~near_ped):
            d = np.sqrt(((nxy[lo[i]:hi[i]] - txy[i]) ** 2).sum(-1))
            in_noise[i] = bool((d <= noise_radius_m).any())
    noise_hit = in_noise & ~near_ped

    scored = tr[near_ped]
    gt = ped.assign(visible=1)[["frame", "t", "id", "x", "y", "visible"]]
    if len(gt):
        s = evaluate(scored[["t", "frame", "id", "x", "y"]], gt, radius_m)
        hota, idf1 = s.hota, s.idf1
    else:
        hota = idf1 = 0.0
    ids = tr["id"].to_numpy(np.int64)
    scored_mask = near_ped | noise_hit
    per_id_scored = pd.Series(scored_mask).groupby(ids).sum()
    per_id_noise = pd.Series(noise_hit).groupby(ids).sum()
    scored_ids = int((per_id_scored > 0).sum())
    noise_ids = int(((per_id_noise * 2 >= per_id_scored) & (per_id_scored > 0)).sum())
    return LabelScores(
        hota=float(hota),
        idf1=float(idf1),
        noise_hits=int(noise_hit.sum()),
        noise_ids=noise_ids,
        scored_ids=scored_ids,
        noise_id_share=noise_ids / scored_ids if scored_ids else 0.0,
        unscored_rows=int((~scored_mask).sum()),
        matched_label_rows=matched,
    )
