"""PaTS: per-pixel temporal scoring with the cluster-aware hold and the ID-protection cap.

Scores are uint8 (H, W) in [0, score_max]. Each frame: +1 where the (masked) foreground is set,
-1 elsewhere except on held pixels; then the cap inside the protection discs.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from pipeline.detect.types import Cluster


def hold_indices(
    previous_red: Sequence[Cluster], foreground: NDArray[np.bool_], fraction: float
) -> NDArray[np.int64] | None:
    """Flat indices (row * W + col) of the pixels that must not be decremented this frame, or
    None when there are none: all pixels of each red cluster of the previous frame with at
    least ``fraction`` of its pixels in ``foreground`` (bool (H, W)) now."""
    cls = [cl for cl in previous_red if cl.n_points > 0]
    if not cls:
        return None
    w = foreground.shape[1]
    if len(cls) == 1:
        rows, cols = cls[0].rows, cls[0].cols
    else:
        rows = np.concatenate([cl.rows for cl in cls])
        cols = np.concatenate([cl.cols for cl in cls])
    flat = rows.astype(np.int64) * w + cols
    on = np.ascontiguousarray(foreground).ravel()[flat].view(np.uint8)
    n = np.array([cl.n_points for cl in cls], dtype=np.int64)
    starts = np.zeros(len(cls), dtype=np.int64)
    np.cumsum(n[:-1], out=starts[1:])
    held = np.add.reduceat(on, starts, dtype=np.int64) >= fraction * n
    if held.all():
        return flat
    if not held.any():
        return None
    return flat[np.repeat(held, n)]


def hold_mask(
    previous_red: Sequence[Cluster], foreground: NDArray[np.bool_], fraction: float
) -> NDArray[np.bool_] | None:
    """Pixels that must not be decremented this frame, bool (H, W), or None when there are none.

    For each red cluster of the previous frame, if at least ``fraction`` of its pixels are
    foreground now, all of its pixels are held (see `hold_indices`).
    """
    idx = hold_indices(previous_red, foreground, fraction)
    if idx is None:
        return None
    held = np.zeros(foreground.shape, dtype=bool)
    held.ravel()[idx] = True
    return held


def update_scores(
    scores: NDArray[np.uint8],
    foreground: NDArray[np.bool_],
    held: NDArray[np.bool_] | None,
    score_max: int,
) -> NDArray[np.uint8]:
    """New scores (a new uint8 array): min(max, s+1) on foreground, max(0, s-1) elsewhere
    except where ``held`` (bool (H, W) or None)."""
    idx = None if held is None else np.flatnonzero(held)
    return update_scores_idx(scores, foreground, idx, score_max)


def update_scores_idx(
    scores: NDArray[np.uint8],
    foreground: NDArray[np.bool_],
    held_idx: NDArray[np.int64] | None,
    score_max: int,
) -> NDArray[np.uint8]:
    """`update_scores` with the held pixels given as flat indices (`hold_indices`) or None.

    min(max, s + 1) on foreground, max(0, s - 1) elsewhere, min(max, s) on held pixels that are
    not foreground; a new uint8 (H, W) array."""
    fg = np.ascontiguousarray(foreground).view(np.uint8)
    out = cv2.add(scores, fg)
    cv2.subtract(out, fg ^ np.uint8(1), dst=out)
    cv2.min(out, score_max, dst=out)
    if held_idx is not None and held_idx.size:
        sel = held_idx[fg.ravel()[held_idx] == 0]
        out.ravel()[sel] = np.minimum(np.ascontiguousarray(scores).ravel()[sel], score_max)
    return np.asarray(out, dtype=np.uint8)


def protection_mask(
    shape: tuple[int, int],
    col_x: NDArray[np.float64],
    row_y: NDArray[np.float64],
    protected_xy: NDArray[np.float64],
    radius_m: float,
) -> NDArray[np.bool_] | None:
    """Union of discs of ``radius_m`` around ``protected_xy`` (P, 2) metres, bool (H, W) or None.

    ``col_x`` (W,) and ``row_y`` (H,) are the pixel-centre coordinates; a pixel is inside when
    its centre is within the radius (<=).
    """
    pts = np.asarray(protected_xy, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0 or radius_m <= 0.0:
        return None
    h, w = shape
    out = np.zeros(shape, dtype=bool)
    px = float(col_x[1] - col_x[0]) if w > 1 else 1.0
    py = float(row_y[1] - row_y[0]) if h > 1 else 1.0
    r2 = radius_m * radius_m
    any_set = False
    for x, y in pts:
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        c0 = max(0, int(np.floor((x - radius_m - col_x[0]) / px)))
        c1 = min(w - 1, int(np.ceil((x + radius_m - col_x[0]) / px)))
        r0 = max(0, int(np.floor((y - radius_m - row_y[0]) / py)))
        r1 = min(h - 1, int(np.ceil((y + radius_m - row_y[0]) / py)))
        if c0 > c1 or r0 > r1:
            continue
        dx = col_x[c0 : c1 + 1] - x
        dy = row_y[r0 : r1 + 1] - y
        disc = (dy[:, None] ** 2 + dx[None, :] ** 2) <= r2 * (1.0 + 1e-12)
        out[r0 : r1 + 1, c0 : c1 + 1] |= disc
        any_set = True
    return out if any_set else None


def apply_cap(
    scores: NDArray[np.uint8], region: NDArray[np.bool_] | None, cap: int
) -> NDArray[np.uint8]:
    """Scores with s <= cap inside ``region`` (in place on ``scores``, which is returned)."""
    if region is not None:
        np.minimum(scores, np.uint8(cap), out=scores, where=region)
    return scores


def bands(
    scores: NDArray[np.uint8], red_min: int, blue_min: int
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Red band (s >= red_min) and blue band (blue_min <= s < red_min), bool (H, W) each."""
    red = scores >= red_min
    # blue_min <= s < red_min in one pass: s - blue_min wraps around below blue_min
    blue = (scores - np.uint8(blue_min)) < np.uint8(red_min - blue_min)
    return red, blue
