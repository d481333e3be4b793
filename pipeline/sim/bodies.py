"""Geometry of the simulated scene: ray occlusion by segments and bodies, slant ranges, walker
body scatterers and mirror images (used by `pipeline.sim.session`).

Coordinates: metres in the sensor frame (sensor at the origin, x right, y ahead).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from pipeline.sim.scenes import Face

Arr = NDArray[np.float64]


# ----------------------------------------------------------------------------- geometry helpers


def _cross(ax: Arr, ay: Arr, bx: Arr, by: Arr) -> Arr:
    return np.asarray(ax * by - ay * bx)


def blocked_by_segments(px: Arr, py: Arr, owner: NDArray[np.int64], seg: Arr, seg_owner: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Whether the ray sensor -> point (K points) crosses any segment (E, 4: x0, y0, x1, y1) of another owner."""
    if seg.shape[0] == 0 or px.size == 0:
        return np.zeros(px.shape, bool)
    dx, dy = px[:, None], py[:, None]
    ax, ay = seg[None, :, 0], seg[None, :, 1]
    ex, ey = seg[None, :, 2] - ax, seg[None, :, 3] - ay
    den = _cross(dx, dy, ex, ey)
    ok = np.abs(den) > 1e-12
    den = np.where(ok, den, 1.0)
    t = _cross(ax, ay, ex, ey) / den
    u = _cross(ax, ay, dx, dy) / den
    hit = ok & (t > 1e-6) & (t < 1.0 - 1e-3) & (u >= 0.0) & (u <= 1.0) & (owner[:, None] != seg_owner[None, :])
    return np.asarray(hit.any(axis=1))


def blocked_by_circles(px: Arr, py: Arr, owner: NDArray[np.int64], cx: Arr, cy: Arr, rad: Arr, c_owner: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Whether the ray sensor -> point passes through a circle (walker body) of another owner in front of it."""
    if cx.size == 0 or px.size == 0:
        return np.zeros(px.shape, bool)
    pp = px[:, None] ** 2 + py[:, None] ** 2
    t = (cx[None, :] * px[:, None] + cy[None, :] * py[:, None]) / np.maximum(pp, 1e-12)
    ddx = cx[None, :] - t * px[:, None]
    ddy = cy[None, :] - t * py[:, None]
    dist = np.hypot(ddx, ddy)
    plen = np.sqrt(pp)
    front = (t > 0) & (t * plen < plen - rad[None, :] - 0.02)
    hit = front & (dist < rad[None, :]) & (owner[:, None] != c_owner[None, :])
    return np.asarray(hit.any(axis=1))


def _slant(px: Arr, py: Arr, h: Arr | float, hs: float) -> Arr:
    return np.asarray(np.sqrt(px**2 + py**2 + (np.asarray(h) - hs) ** 2))


# ----------------------------------------------------------------------------- walkers


N_TORSO = 5
N_LEG = 2  # points per leg
N_PARTS = N_TORSO + 2 * N_LEG


def body_points(c: Arr, v: Arr, t: float, radius: float, gait_phase0: float) -> tuple[Arr, Arr, Arr, Arr]:
    """Scatterer points of a walker's body: x, y, height class (0 torso, 1 leg), weight; (N_PARTS,) each.

    Torso: points on the near half of a vertical cylinder; legs: two thin cylinders swinging
    along the heading with the gait (stride grows with speed; feet together when standing).
    """
    beta = math.atan2(-c[1], -c[0])  # direction from body to sensor
    alpha = np.deg2rad(np.linspace(-60.0, 60.0, N_TORSO))
    tx = c[0] + radius * np.cos(beta + alpha)
    ty = c[1] + radius * np.sin(beta + alpha)
    tw = np.cos(alpha)
    speed = float(np.hypot(*v))
    head = np.array([1.0, 0.0]) if speed < 1e-6 else v / speed
    perp = np.array([-head[1], head[0]])
    f_step = 0.9 * math.sqrt(max(speed, 0.3) / 1.3)  # gait cycles per second
    amp = 0.32 * min(speed / 1.3, 1.3)
    swing = amp * math.sin(2 * math.pi * f_step * t + gait_phase0)
    lx: list[float] = []
    ly: list[float] = []
    for side in (-1.0, 1.0):
        lc = c + head * (side * swing) + perp * (side * 0.09)
        b2 = math.atan2(-lc[1], -lc[0])
        for a in (-0.4, 0.4):
            lx.append(lc[0] + 0.06 * math.cos(b2 + a))
            ly.append(lc[1] + 0.06 * math.sin(b2 + a))
    x = np.concatenate([tx, np.asarray(lx)])
    y = np.concatenate([ty, np.asarray(ly)])
    kind = np.concatenate([np.zeros(N_TORSO), np.ones(2 * N_LEG)])
    w = np.concatenate([tw, np.full(2 * N_LEG, 0.8)])
    return x, y, kind, w


def mirror_point(px: float, py: float, face: Face) -> tuple[float, float] | None:
    """Mirror image of a point in a face's plane, or None when the face does not reflect it to the sensor."""
    p0, p1 = np.asarray(face.p0, float), np.asarray(face.p1, float)
    e = p1 - p0
    L = float(np.hypot(*e))
    if L < 1e-6:
        return None
    e /= L
    n = np.array([-e[1], e[0]])
    p = np.array([px, py])
    ds, dp = float(np.dot(-p0, n)), float(np.dot(p - p0, n))
    if ds * dp <= 0:  # not on the sensor's side
        return None
    img = p - 2 * dp * n
    # the ray sensor -> image must cross the face inside its extent
    den = float(np.dot(img, n))
    if abs(den) < 1e-9:
        return None
    s = float(np.dot(p0, n)) / den
    q = s * img
    u = float(np.dot(q - p0, e))
    if not (0.0 <= s <= 1.0 and 0.0 <= u <= L):
        return None
    return float(img[0]), float(img[1])
