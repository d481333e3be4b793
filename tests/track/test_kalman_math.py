"""Kalman maths against hand values and the textbook (non-batched) formulas."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.track import kalman_math as km


def test_transition_and_process_noise_by_hand() -> None:
    F = km.cv_transition(0.5)
    np.testing.assert_array_equal(F[0], [1, 0, 0.5, 0])
    np.testing.assert_array_equal(F[1], [0, 1, 0, 0.5])
    Q = km.cv_process_noise(0.5, 2.0)  # sigma_a^2 = 4
    assert Q[0, 0] == pytest.approx(4 * 0.5**4 / 4)
    assert Q[0, 2] == pytest.approx(4 * 0.5**3 / 2)
    assert Q[2, 2] == pytest.approx(4 * 0.5**2)
    assert Q[0, 1] == 0.0
    assert km.cv_transition(np.array([0.25, 1.0])).shape == (2, 4, 4)


def test_predict_and_update_match_the_textbook() -> None:
    rng = np.random.default_rng(1)
    A = rng.normal(size=(3, 4, 4))
    P = A @ np.swapaxes(A, -1, -2) + np.eye(4)
    x = rng.normal(size=(3, 4))
    z = rng.normal(size=(3, 2))
    R = np.diag([0.04, 0.09])
    F, Q = km.cv_transition(0.3), km.cv_process_noise(0.3, 1.0)
    xp, Pp = km.predict(x, P, F, Q)
    xu, Pu = km.update(xp, Pp, z, R)
    H = km.H_POS
    for i in range(3):
        xpi = F @ x[i]
        Ppi = F @ P[i] @ F.T + Q
        np.testing.assert_allclose(xp[i], xpi)
        np.testing.assert_allclose(Pp[i], Ppi)
        S = H @ Ppi @ H.T + R
        K = Ppi @ H.T @ np.linalg.inv(S)
        np.testing.assert_allclose(xu[i], xpi + K @ (z[i] - H @ xpi))
        IKH = np.eye(4) - K @ H
        np.testing.assert_allclose(Pu[i], IKH @ Ppi @ IKH.T + K @ R @ K.T, atol=1e-12)
        y = z[i] - H @ xpi
        assert km.mahalanobis2(y, S) == pytest.approx(float(y @ np.linalg.inv(S) @ y))


def test_uncertainty_grows_with_elapsed_time() -> None:
    P = np.eye(4) * 0.01
    x = np.zeros(4)
    _, P1 = km.predict(x, P, km.cv_transition(0.25), km.cv_process_noise(0.25, 1.5))
    _, P3 = km.predict(x, P, km.cv_transition(0.75), km.cv_process_noise(0.75, 1.5))
    assert P3[0, 0] > P1[0, 0] > P[0, 0]
