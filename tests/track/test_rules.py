"""Known answers for each tracker rule, for both trackers: gate, confirmation, coasting,
retirement. Every threshold is read from the params model (the configured defaults), so the
tests follow a retune; each is probed on both sides of its edge (just inside / just outside,
exactly N / N - 1), so an off-by-one or a dropped condition in the code fails.

The trackers' other features (shadows, shared detections, merging, revival, hand-over, static
and liveness rules) need several tracks or liveness input and stay inert on the single track
these tests use: big detections (``N_POINTS``), no liveness, one track."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from pipeline.detect.types import Detection, MetreBox
from pipeline.track.kalman import KalmanState, _ro, kalman_step
from pipeline.track.nearest import NearestState, NearestTrack, nearest_step
from pipeline.track.params import KalmanParams, NearestParams, TrackerParams
from pipeline.track.step import init_track_state, track_step

N_POINTS = 10_000  # pixels of a scripted detection (far above any static_min_points)
EPS = 1e-4  # metres: "just inside" / "just outside" an edge
X0, Y0 = 0.0, 3.0  # where the scripted track stands (m)


def det(x: float, y: float) -> Detection:
    return Detection(x=x, y=y, n_points=N_POINTS, extent_m=0.3, box_m=MetreBox(x - 0.15, y - 0.15, x + 0.15, y + 0.15))


def nearest_defaults() -> NearestParams:
    return TrackerParams(kind="nearest").nearest


def kalman_defaults() -> KalmanParams:
    return TrackerParams(kind="kalman").kalman


def step_dt(max_misses: int, max_coast_s: float) -> float:
    """A frame interval (s) at which max_misses + 1 missed frames stay inside max_coast_s, so
    the miss count (not the time-gap rule) decides retirement."""
    return min(0.25, max_coast_s / (max_misses + 2))


# ---- nearest ---------------------------------------------------------------------------------
def nearest_confirmed(t: float = 10.0, misses: int = 0) -> NearestState:
    """One confirmed nearest track standing at (X0, Y0), last seen at ``t``."""
    tr = NearestTrack(id=1, x=X0, y=Y0, t_seen=t, vx=0.0, vy=0.0, streak=0 if misses else 5, hits=5, misses=misses)
    return NearestState(tracks=(tr,), next_id=2, frames=5, t=t)


@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.6, -0.8)])
def test_nearest_gate_edge(direction: tuple[float, float]) -> None:
    """A detection ``gate_m`` - EPS from the last seen centroid is taken; + EPS is not (the
    track misses and the detection starts a candidate)."""
    p = nearest_defaults()
    for r, taken in ((p.gate_m - EPS, True), (p.gate_m + EPS, False)):
        d = det(X0 + r * direction[0], Y0 + r * direction[1])
        st, out = nearest_step(nearest_confirmed(), [d], 10.25, p)
        (tr,) = out.tracks
        assert tr.id == 1
        assert (tr.misses, tr.detection_index) == ((0, 0) if taken else (1, -1)), r
        assert len(st.tracks) == (1 if taken else 2)  # outside: a new candidate from it


def test_nearest_gate_lower_edge() -> None:
    """``gate_min_m`` (here half the configured gate_m): a detection nearer than it is not taken."""
    base = nearest_defaults()
    p = base.model_copy(update={"gate_min_m": base.gate_m / 2})
    for r, taken in ((p.gate_min_m - EPS, False), (p.gate_min_m + EPS, True)):
        _, out = nearest_step(nearest_confirmed(), [det(X0 + r, Y0)], 10.25, p)
        assert out.tracks[0].misses == (0 if taken else 1), r


def test_nearest_confirms_on_exactly_confirm_hits_consecutive_hits() -> None:
    """The ID appears on hit number ``confirm_hits`` (frame index confirm_hits - 1), never
    before; a miss before that drops the candidate (hits must be consecutive)."""
    p = nearest_defaults()
    n = p.confirm_hits
    st = NearestState()
    first = None
    for k in range(n + 2):
        st, out = nearest_step(st, [det(X0 + 0.05 * k, Y0)], 0.25 * k, p)
        if out.tracks and first is None:
            first = k
    assert first == n - 1
    if n >= 2:  # n - 1 hits, a miss, n - 1 hits: never confirmed
        st = NearestState()
        frames = [[det(X0, Y0)]] * (n - 1) + [[]] + [[det(X0, Y0)]] * (n - 1)
        for k, ds in enumerate(frames):
            st, out = nearest_step(st, ds, 0.25 * k, p)
            assert not out.tracks, k
            if not ds:
                assert st.tracks == ()  # the miss dropped the candidate


def test_nearest_coasts_at_the_last_seen_position_then_retires_after_max_misses() -> None:
    """Missed frames 1..max_misses: reported ``coasting`` at its last seen centroid with
    misses = k; the next miss retires it. A hit on the last tolerated miss keeps the ID."""
    p = nearest_defaults()
    dt = step_dt(p.max_misses, p.max_coast_s)
    st: NearestState = nearest_confirmed(t=0.0)
    for k in range(1, p.max_misses + 1):
        st, out = nearest_step(st, [], k * dt, p)
        (tr,) = out.tracks
        assert (tr.id, tr.status, tr.misses, tr.x, tr.y) == (1, "coasting", k, X0, Y0)
    st, out = nearest_step(st, [], (p.max_misses + 1) * dt, p)
    assert out.tracks == () and st.tracks == ()
    # the same, re-acquired on the last tolerated miss's next frame: same ID
    st = nearest_confirmed(t=0.0)
    for k in range(1, p.max_misses + 1):
        st, _ = nearest_step(st, [], k * dt, p)
    st, out = nearest_step(st, [det(X0 + 0.1, Y0)], (p.max_misses + 1) * dt, p)
    assert [(tr.id, tr.status, tr.misses) for tr in out.tracks] == [(1, "confirmed", 0)]


# ---- kalman ----------------------------------------------------------------------------------
def kalman_confirmed(
    pos_var: float, vx: float = 0.0, vy: float = 0.0, t: float = 10.0, misses: int = 0
) -> KalmanState:
    """One confirmed kalman track at (X0, Y0) with velocity (vx, vy) at time ``t``, position
    variance ``pos_var`` (m^2) per axis and a known (zero) velocity variance."""
    P = np.diag([pos_var, pos_var, 0.0, 0.0])[None]

    def i64(v: int) -> NDArray[np.int64]:
        return _ro(np.array([v], np.int64))

    return KalmanState(
        ids=i64(1), X=_ro(np.array([[X0, Y0, vx, vy]])), P=_ro(P),
        birth=_ro(np.array([[X0 - 3.0, Y0]])), streak=i64(0 if misses else 10), hits=i64(10),
        misses=i64(misses), age=i64(10), birth_t=_ro(np.array([t - 5.0])),
        pts=_ro(np.array([float(N_POINTS)])), live=_ro(np.array([np.nan])),
        seen_t=_ro(np.array([t - 0.25 * misses])), next_id=2, frames=10, t=t,
    )


def innovation_var(p: KalmanParams, pos_var: float, dt: float) -> float:
    """Per-axis innovation variance (m^2) after predicting ``dt`` s from `kalman_confirmed`:
    position variance + white-acceleration noise sigma_a^2 dt^4 / 4 + measurement noise."""
    return pos_var + p.accel_sigma**2 * dt**4 / 4.0 + p.meas_sigma_m**2


def _taken(st: KalmanState) -> bool:
    i = int(np.flatnonzero(st.ids == 1)[0])
    return int(st.misses[i]) == 0


@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.6, 0.8)])
def test_kalman_chi2_gate_edge(direction: tuple[float, float]) -> None:
    """Mahalanobis gate: with an isotropic innovation covariance s I, a detection is taken
    iff its distance from the prediction is <= sqrt(gate_chi2 * s): EPS inside is taken, EPS
    outside is not (the metric cap is far: radius set to half of max_gate_m)."""
    p = kalman_defaults().model_copy(update={"gate": "mahalanobis"})
    dt = 0.25
    r_target = 0.5 * p.max_gate_m
    pos_var = max(r_target**2 / p.gate_chi2 - innovation_var(p, 0.0, dt), 1e-4)
    radius = math.sqrt(p.gate_chi2 * innovation_var(p, pos_var, dt))
    assert radius < p.max_gate_m - 10 * EPS  # the chi2 edge, not the cap, is probed
    for r, taken in ((radius - EPS, True), (radius + EPS, False)):
        d = det(X0 + r * direction[0], Y0 + r * direction[1])
        st, out = kalman_step(kalman_confirmed(pos_var), [d], 10.0 + dt, p)
        assert _taken(st) == taken, (r, radius)
        (tr,) = out.tracks
        assert tr.detection_index == (0 if taken else -1)


@pytest.mark.parametrize("coasting", [False, True], ids=["hit-last-frame", "missed-last-frame"])
def test_kalman_metric_cap_edge(coasting: bool) -> None:
    """An uncertain track (wide chi2 gate) is still capped at ``max_gate_m`` from its
    prediction; a track that missed the last frame at max(max_gate_m, reacquire_gate_m)
    (reacquire_gate_m raised to max_gate_m + 0.5 m here if the configured one adds nothing)."""
    base = kalman_defaults()
    p = base.model_copy(update={"reacquire_gate_m": max(base.reacquire_gate_m, base.max_gate_m + 0.5)})
    cap = max(p.max_gate_m, p.reacquire_gate_m) if coasting else p.max_gate_m
    pos_var = 100.0  # chi2 radius ~ sqrt(13.8 * 100) m: far beyond any cap
    assert math.sqrt(p.gate_chi2 * innovation_var(p, pos_var, 0.25)) > cap + 1.0
    for r, taken in ((cap - EPS, True), (cap + EPS, False)):
        st, _ = kalman_step(kalman_confirmed(pos_var, misses=int(coasting)), [det(X0 + r, Y0)], 10.25, p)
        assert _taken(st) == taken, (r, cap)


def test_kalman_metric_gate_kind_edge() -> None:
    """``gate = "metric"``: taken iff within ``gate_m`` of the prediction."""
    base = kalman_defaults()
    p = KalmanParams.model_validate({**base.model_dump(), "gate": "metric", "shadow_width_m": 0.0,
                                     "gate_m": min(base.gate_m, base.max_gate_m)})
    for r, taken in ((p.gate_m - EPS, True), (p.gate_m + EPS, False)):
        st, _ = kalman_step(kalman_confirmed(100.0), [det(X0, Y0 + r)], 10.25, p)
        assert _taken(st) == taken, r


def test_kalman_confirms_on_exactly_confirm_hits_consecutive_hits() -> None:
    """With the displacement rule met from the start (min_displacement_m = 0 here; it has
    its own test below), the ID appears on hit number ``confirm_hits``, never before; a miss
    in between starts the count again."""
    base = kalman_defaults()
    p = base.model_copy(update={"min_displacement_m": 0.0})
    n = p.confirm_hits
    st = init_track_state(TrackerParams(kind="kalman", kalman=p))
    first = None
    for k in range(n + 2):
        st, out = track_step(st, [det(X0, Y0)], 0.25 * k, TrackerParams(kind="kalman", kalman=p))
        if out.tracks and first is None:
            first = k
    assert first == n - 1
    if n >= 2:  # n - 1 hits, a miss (the streak restarts), n - 1 hits: never confirmed
        st = init_track_state(TrackerParams(kind="kalman", kalman=p))
        frames = [[det(X0, Y0)]] * (n - 1) + [[]] + [[det(X0, Y0)]] * (n - 1)
        for k, ds in enumerate(frames):
            st, out = track_step(st, ds, 0.25 * k, TrackerParams(kind="kalman", kalman=p))
            assert not out.tracks, k
            if not ds:  # the tentative survives a miss only if tentative_max_misses allows it
                assert isinstance(st, KalmanState) and st.n == (1 if p.tentative_max_misses >= 1 else 0)


def test_kalman_confirmation_waits_for_min_displacement() -> None:
    """With the configured ``min_displacement_m``: a candidate that has its hits but has not
    moved that far from its birth point gets no ID; it gets it on the first hit where its
    filtered position is min_displacement_m away."""
    p = kalman_defaults()
    assert p.min_displacement_m > 0
    tp = TrackerParams(kind="kalman", kalman=p)
    st = init_track_state(tp)
    step = 0.5 * p.min_displacement_m / p.confirm_hits  # slow enough to need more than confirm_hits hits
    promoted_at = None
    for k in range(60):
        st, out = track_step(st, [det(X0 + step * k, Y0)], 0.25 * k, tp)
        if out.tracks:
            promoted_at = k
            break
        assert isinstance(st, KalmanState) and st.n == 1 and st.ids[0] == 0
        moved = float(np.hypot(*(st.X[0, :2] - st.birth[0])))
        if st.streak[0] >= p.confirm_hits:
            assert moved < p.min_displacement_m, k  # had the hits, not the displacement
    assert promoted_at is not None and promoted_at > p.confirm_hits - 1
    assert isinstance(st, KalmanState)
    moved = float(np.hypot(*(st.X[0, :2] - st.birth[0])))
    assert moved >= p.min_displacement_m


def test_kalman_coasts_on_the_prediction() -> None:
    """Missed frames: the state follows the constant-velocity prediction, x += v dt, with the
    speed halved every ``coast_speed_halflife_s`` (0 = kept), and the position uncertainty
    grows; reported as ``coasting`` at that position while misses <= report_max_misses."""
    p = kalman_defaults()
    dt = step_dt(p.max_misses, p.max_coast_s)
    vx, vy = 1.0, -0.4
    assert math.hypot(vx, vy) <= p.max_speed
    st = kalman_confirmed(0.01, vx, vy, t=0.0)
    x, y = X0, Y0
    var = st.P[0, 0, 0]
    decay = 0.5 ** (dt / p.coast_speed_halflife_s) if p.coast_speed_halflife_s > 0 else 1.0
    for k in range(1, p.max_misses + 1):
        st, out = kalman_step(st, [], k * dt, p)
        x, y = x + vx * dt, y + vy * dt
        vx, vy = vx * decay, vy * decay
        np.testing.assert_allclose(st.X[0], [x, y, vx, vy], rtol=0, atol=1e-12)
        assert st.P[0, 0, 0] > var and st.misses[0] == k
        var = st.P[0, 0, 0]
        if k <= p.report_max_misses:
            (tr,) = out.tracks
            assert (tr.id, tr.status, tr.misses) == (1, "coasting", k)
            assert (tr.x, tr.y) == pytest.approx((x, y), abs=1e-12)
        else:
            assert out.tracks == ()  # hidden, still kept


def test_kalman_retires_after_exactly_max_misses() -> None:
    """The track is kept through ``max_misses`` consecutive misses and retired on the next;
    re-acquired on that frame instead, it keeps its ID."""
    p = kalman_defaults()
    dt = step_dt(p.max_misses, p.max_coast_s)
    st = kalman_confirmed(0.01, t=0.0)
    for k in range(1, p.max_misses + 1):
        st, _ = kalman_step(st, [], k * dt, p)
        assert st.ids.tolist() == [1] and st.misses.tolist() == [k]
    gone, out = kalman_step(st, [], (p.max_misses + 1) * dt, p)
    assert gone.n == 0 and out.tracks == ()
    back, out = kalman_step(st, [det(X0, Y0)], (p.max_misses + 1) * dt, p)
    assert [(tr.id, tr.status, tr.misses) for tr in out.tracks] == [(1, "confirmed", 0)]
    assert back.next_id == 2  # no new ID was handed out
