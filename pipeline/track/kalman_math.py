"""Pure Kalman-filter maths for a 2-D constant-velocity model (filterpy style, no state).

State vector ``x = [x, y, vx, vy]`` (m, m, m/s, m/s), covariance ``P`` (4, 4). Every function
broadcasts over leading batch axes: ``x`` (..., 4), ``P`` (..., 4, 4), ``dt`` scalar or (...).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

#: Measurement matrix: the position part of the state, shape (2, 4).
H_POS: F64 = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])


def cv_transition(dt: ArrayLike) -> F64:
    """Constant-velocity transition matrix for elapsed time ``dt`` (s): shape (..., 4, 4)."""
    d = np.asarray(dt, dtype=np.float64)
    F: F64
    if d.ndim == 0:
        F = np.eye(4)
    else:
        F = np.zeros(d.shape + (4, 4))
        F[..., range(4), range(4)] = 1.0
    F[..., 0, 2] = d
    F[..., 1, 3] = d
    return F


def cv_process_noise(dt: ArrayLike, accel_sigma: float) -> F64:
    """Discrete white-noise-acceleration covariance over ``dt`` (s): shape (..., 4, 4).

    Per axis ``sigma_a^2 * [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]`` so the uncertainty added grows
    with the real time elapsed (missed frames and jittered timestamps included).
    """
    d = np.asarray(dt, dtype=np.float64)
    q = accel_sigma**2
    Q = np.zeros(d.shape + (4, 4))
    a, b, c = q * d**4 / 4.0, q * d**3 / 2.0, q * d**2
    for p, v in ((0, 2), (1, 3)):
        Q[..., p, p] = a
        Q[..., p, v] = b
        Q[..., v, p] = b
        Q[..., v, v] = c
    return Q


def predict(x: F64, P: F64, F: F64, Q: F64) -> tuple[F64, F64]:
    """Time update: ``x' = F x``, ``P' = F P F^T + Q``. Shapes (..., 4) and (..., 4, 4)."""
    x_new = (F @ x[..., None])[..., 0]
    P_new = F @ P @ np.swapaxes(F, -1, -2) + Q
    return x_new, P_new


def innovation(x: F64, P: F64, z: F64, R: F64, H: F64 = H_POS) -> tuple[F64, F64]:
    """Innovation ``y = z - H x`` (..., 2) and its covariance ``S = H P H^T + R`` (..., 2, 2)."""
    y = z - (H @ x[..., None])[..., 0]
    S = H @ P @ H.T + R
    return y, S


def inv2(S: F64) -> F64:
    """Inverse of symmetric 2x2 matrices (..., 2, 2) by the closed form."""
    a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
    det = a * d - b * c
    out = np.empty_like(S)
    out[..., 0, 0] = d / det
    out[..., 0, 1] = -b / det
    out[..., 1, 0] = -c / det
    out[..., 1, 1] = a / det
    return out


def mahalanobis2(y: F64, S: F64) -> F64:
    """Squared Mahalanobis distance ``y^T S^-1 y`` for innovations (..., 2) and S (..., 2, 2)."""
    sol = np.linalg.solve(S, y[..., None])[..., 0]
    return np.asarray(np.einsum("...i,...i->...", y, sol), dtype=np.float64)


def update(x: F64, P: F64, z: F64, R: F64, H: F64 = H_POS) -> tuple[F64, F64]:
    """Measurement update with a 2-D measurement ``z`` (..., 2), noise ``R`` (2, 2), ``H`` (2, 4).

    Gain ``K = P H^T S^-1``; posterior ``x + K y`` and ``P - K S K^T`` (equal to the Joseph form
    for this optimal gain), symmetrised. Returns ``x`` (..., 4) and ``P`` (..., 4, 4).
    """
    PHt = P @ H.T
    S = H @ PHt + R
    K = PHt @ inv2(S)
    y = z - (H @ x[..., None])[..., 0]
    x_new = x + (K @ y[..., None])[..., 0]
    P_new = P - K @ S @ np.swapaxes(K, -1, -2)
    P_new = 0.5 * (P_new + np.swapaxes(P_new, -1, -2))
    return x_new, P_new
