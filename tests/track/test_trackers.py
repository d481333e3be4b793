"""Scripted detection sequences with known answers, for both trackers."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from pipeline.detect.types import Detection
from pipeline.track.kalman import KalmanState, _shadowed
from pipeline.track.params import KalmanParams, NearestParams, TrackerParams
from pipeline.track.step import Tracker, init_track_state, track_step
from tests.track.helpers import det, ids_at, run

NEAREST = TrackerParams(kind="nearest")
# the kalman tracker with every optional mechanism off (no sharing, shadows, revival, liveness
# rules; 0.5 m displacement, consecutive hits, 4 misses, 2 reported): the tests of each
# mechanism switch on only the one they test. The package defaults (`KalmanParams()`) are the
# tuned settings with most of them on.
PLAIN_KALMAN = KalmanParams(
    min_displacement_m=0.5, tentative_max_misses=0, max_misses=4, report_max_misses=2,
    reacquire_gate_m=1.2, protect_radius_m=0.7, share_gate_m=0.0, shadow_width_m=0.0,
    shadow_depth_m=0.2, revive_s=0.0, live_confirm_level=0.0, live_confirm_hits=4, live_floor=0.0,
)
KALMAN = TrackerParams(kind="kalman", kalman=PLAIN_KALMAN)


def plain_kalman(**changes: object) -> KalmanParams:
    """`PLAIN_KALMAN` with ``changes`` (validated)."""
    return KalmanParams.model_validate({**PLAIN_KALMAN.model_dump(), **changes})


# the retirement rule (5th consecutive miss retires, every coasting frame reported)
KALMAN_SHORT = TrackerParams(
    kind="kalman", kalman=PLAIN_KALMAN.model_copy(update={"max_misses": 4, "report_max_misses": 4})
)
BOTH = [NEAREST, KALMAN]


def walker(n: int, x0: float = -2.0, y0: float = 2.0, vx: float = 1.0, vy: float = 0.0,
           dt: float = 0.25) -> list[tuple[float, float]]:
    return [(x0 + vx * dt * k, y0 + vy * dt * k) for k in range(n)]


def crossing() -> list[list[tuple[float, float]]]:
    """A goes (-2, 1) -> (2, 3) and B (-2, 3) -> (2, 1) at 4 Hz; they meet at (0, 2) in frame 8,
    where the detector sees one merged detection, a little above the meeting point."""
    a = walker(17, -2.0, 1.0, 1.0, 0.5)
    b = walker(17, -2.0, 3.0, 1.0, -0.5)
    return [[(0.0, 2.05)] if k == 8 else [a[k], b[k]] for k in range(17)]


def test_kalman_keeps_ids_through_a_crossing() -> None:
    outs = run(crossing(), KALMAN)
    before = ids_at(outs[6])
    assert len(before) == 2
    id_low = min(before, key=lambda i: before[i][1])  # A is the lower one before the crossing
    after = ids_at(outs[12])
    assert set(after) == set(before)
    assert after[id_low][1] > 2.4  # A continued upwards: it kept its ID
    assert max(tr.id for o in outs for tr in o.tracks) == 2


def test_nearest_swaps_ids_at_the_same_crossing() -> None:
    # The dissertation's weakness: no motion model, so the closer last-seen centroid wins.
    outs = run(crossing(), NEAREST)
    before = ids_at(outs[6])
    id_low = min(before, key=lambda i: before[i][1])
    after = ids_at(outs[12])
    assert after[id_low][1] < 1.6


@pytest.mark.parametrize("params", [NEAREST, KALMAN_SHORT], ids=["nearest", "kalman"])
def test_a_time_gap_longer_than_max_coast_ends_the_track(params: TrackerParams) -> None:
    """Frames missing for 60 s (one step in the recording, no missed frames counted): the
    track is retired instead of coasting 60 s on its last velocity, and the walker seen again
    gets a new ID. A 2 s gap (under max_coast_s = 3 s) keeps the ID."""
    path = walker(12, x0=-1.0, vx=0.5)
    times = [0.25 * k for k in range(8)] + [60.0 + 0.25 * k for k in range(4)]
    frames = [[path[k]] for k in range(8)] + [[path[7]] for _ in range(4)]
    outs = run(frames, params, times)
    assert {tr.id for tr in outs[7].tracks} == {1}
    after = [tr for o in outs[8:] for tr in o.tracks]
    assert 1 not in {tr.id for tr in after}
    assert all(-3.0 <= tr.x <= 3.0 and 0.0 <= tr.y <= 4.0 for tr in after)
    times = [0.25 * k for k in range(8)] + [2.0 + 1.75 + 0.25 * k for k in range(4)]
    frames = [[path[k]] for k in range(8)] + [[path[7]] for _ in range(4)]
    outs = run(frames, params, times)
    assert {tr.id for o in outs[8:] for tr in o.tracks} == {1}


@pytest.mark.parametrize(
    "params", [TrackerParams(kind="nearest", nearest=NearestParams(max_misses=4)), KALMAN_SHORT],
    ids=["nearest", "kalman"],
)
def test_gap_of_three_keeps_id_and_fifth_miss_retires(params: TrackerParams) -> None:
    path = walker(30)
    frames: list[list[tuple[float, float]]] = [[path[k]] for k in range(10)]
    frames += [[], [], []]  # frames 10-12 missed
    frames += [[path[k]] for k in range(13, 18)]
    frames += [[]] * 5  # frames 18-22: misses 1..5
    frames += [[path[23]], [path[24]], [path[25]], [path[26]]]
    outs = run(frames, params)
    assert [tr.id for tr in outs[9].tracks] == [1]
    for k in (10, 11, 12):
        (tr,) = outs[k].tracks
        assert (tr.id, tr.status, tr.misses) == (1, "coasting", k - 9)
    assert [(tr.id, tr.status) for tr in outs[13].tracks] == [(1, "confirmed")]
    for k in range(18, 22):  # misses 1..4 coast
        assert [tr.id for tr in outs[k].tracks] == [1]
        assert outs[k].tracks[0].misses == k - 17
        assert len(outs[k].protected_xy) == 1  # coasting tracks stay protected
    assert outs[22].tracks == ()  # 5th consecutive miss retires
    later = {tr.id for o in outs[23:] for tr in o.tracks}
    assert later == {2}  # a new ID, never 1 again


@pytest.mark.parametrize("params", BOTH, ids=["nearest", "kalman"])
def test_clutter_without_two_consecutive_hits_never_gets_an_id(params: TrackerParams) -> None:
    rng = np.random.default_rng(3)
    frames: list[list[tuple[float, float]]] = []
    for k in range(40):
        if k % 2 == 0:  # the same spot flickers on every other frame, plus random specks
            pts = [(1.0, 2.0)] + [(float(x), float(y)) for x, y in rng.uniform(-2.5, 2.5, (2, 2)) + [0, 1.5]]
        else:
            pts = []
        frames.append(pts)
    outs = run(frames, params)
    assert all(o.tracks == () for o in outs)
    assert all(o.protected_xy.shape == (0, 2) for o in outs)


def test_static_clutter_needs_displacement_under_kalman_only() -> None:
    frames = [[(1.0, 2.0)] for _ in range(12)]
    assert all(o.tracks == () for o in run(frames, KALMAN))  # never moves: never an ID
    outs = run(frames, NEAREST)
    assert [tr.id for tr in outs[1].tracks] == [1]  # the dissertation's rule confirms it


@pytest.mark.parametrize("params", [NEAREST, KALMAN_SHORT], ids=["nearest", "kalman"])
def test_ids_unique_contiguous_and_never_reused(params: TrackerParams) -> None:
    # Walkers appear, vanish for good, and new ones appear at the same places.
    frames: list[list[tuple[float, float]]] = [[] for _ in range(60)]
    for start in (0, 12, 24, 36):
        for lane, y in enumerate((1.2, 2.4)):
            for k, xy in enumerate(walker(8, -1.5 + lane, y, 1.0)):
                frames[start + k + lane].append(xy)
    outs = run(frames, params)
    seen: dict[int, list[int]] = {}
    for k, o in enumerate(outs):
        ids = [tr.id for tr in o.tracks]
        assert len(ids) == len(set(ids))
        for i in ids:
            seen.setdefault(i, []).append(k)
    assert sorted(seen) == list(range(1, 9))  # 8 walkers, numbered 1..8 on confirmation
    for lives in seen.values():
        assert lives == list(range(lives[0], lives[-1] + 1))  # one contiguous life each
    first = sorted(seen, key=lambda i: seen[i][0])
    assert first == sorted(first)  # numbered in order of confirmation


def test_id_counter_lives_in_state_not_in_a_class() -> None:
    frames = [[xy] for xy in walker(6)]
    for params in BOTH:
        a = run(frames, params)
        b = run(frames, params)
        assert {tr.id for o in a for tr in o.tracks} == {tr.id for o in b for tr in o.tracks} == {1}


def test_nearest_velocity_uses_real_elapsed_time() -> None:
    frames = [[(0.0, 2.0)], [(0.25, 2.0)], [], [(0.75, 2.0)], [(1.05, 2.0)]]
    times = [0.0, 0.25, 0.5, 0.75, 1.05]  # frame 2 missed; the last step is 0.30 s long
    outs = run(frames, NEAREST, times)
    assert outs[1].tracks[0].vx == pytest.approx(1.0)
    assert outs[2].tracks[0].status == "coasting"
    assert outs[3].tracks[0].vx == pytest.approx(0.5 / 0.5)  # over the real 0.5 s gap
    assert outs[4].tracks[0].vx == pytest.approx(0.30 / 0.30)
    assert outs[4].tracks[0].v == pytest.approx(1.0)


def test_kalman_velocity_uses_real_timestamps() -> None:
    rng = np.random.default_rng(5)
    times = np.cumsum(rng.uniform(0.15, 0.45, 40))  # irregular frame times
    times[20:23] += 0.0
    frames = [[(-2.0 + 0.8 * t, 1.0 + 0.4 * t)] if k not in (20, 21) else [] for k, t in enumerate(times)]
    pure_cv = TrackerParams(kind="kalman", kalman=plain_kalman(coast_speed_halflife_s=0.0))
    outs = run(frames, pure_cv, times.tolist())
    tr = outs[-1].tracks[0]
    assert tr.vx == pytest.approx(0.8, abs=0.02)
    assert tr.vy == pytest.approx(0.4, abs=0.02)
    coast = outs[21].tracks[0]
    assert coast.status == "coasting"
    assert coast.x == pytest.approx(-2.0 + 0.8 * times[21], abs=0.02)  # predicted to real t
    # With the default coasting slow-down the prediction stops short of the CV one.
    slowed = run(frames, KALMAN, times.tolist())[21].tracks[0]
    assert -2.0 + 0.8 * times[19] < slowed.x < coast.x - 0.02


def test_nearest_gate_is_1_2_m_from_the_last_seen_centroid() -> None:
    frames = [[(0.0, 2.0)], [(0.0, 2.0)], [(1.19, 2.0)], [(2.5, 2.0)]]
    outs = run(frames, NEAREST)
    assert ids_at(outs[2]) == {1: (1.19, 2.0)}
    assert ids_at(outs[3])[1] == (1.19, 2.0)  # 1.31 m away: out of the gate, track coasts


def test_nearest_greedy_matches_closest_pairs_first() -> None:
    frames = [[(0.0, 2.0), (1.0, 2.0)], [(0.0, 2.0), (1.0, 2.0)], [(0.6, 2.0), (1.7, 2.0)]]
    outs = run(frames, NEAREST)
    got = ids_at(outs[2])
    # pairs: track@1.0 -> 0.6 (0.4), track@0.0 -> 0.6 (0.6), track@1.0 -> 1.7 (0.7): greedy
    # takes 0.4 first, so the track at 0.0 cannot reach 1.7 (1.7 m) and coasts.
    assert got[2] == (0.6, 2.0)
    assert got[1] == (0.0, 2.0)
    assert [tr.status for tr in outs[2].tracks] == ["coasting", "confirmed"]


def test_wrapper_and_pure_step_agree() -> None:
    frames = crossing() + [[], [(2.3, 3.2)]]
    for params in BOTH:
        pure = run(frames, params)
        tracker = Tracker(params)
        wrapped = [tracker.update([det(x, y) for x, y in xy], 0.25 * k) for k, xy in enumerate(frames)]
        for a, b in zip(pure, wrapped, strict=True):
            assert a.tracks == b.tracks
            np.testing.assert_array_equal(a.protected_xy, b.protected_xy)
            np.testing.assert_array_equal(a.tentative_xy, b.tentative_xy)
            assert a.protect_radius_m == b.protect_radius_m


def test_protection_radius_per_kind() -> None:
    assert NEAREST.protect_radius_m == 0.5
    assert KALMAN.protect_radius_m == KALMAN.kalman.protect_radius_m == 0.7
    out = run([[xy] for xy in walker(5)], KALMAN)[-1]
    assert out.protect_radius_m == KALMAN.kalman.protect_radius_m


def test_state_is_not_mutated_and_time_must_increase() -> None:
    state = init_track_state(KALMAN)
    s1, _ = track_step(state, [det(0, 2)], 0.0, KALMAN)
    s2, _ = track_step(s1, [det(0.25, 2)], 0.25, KALMAN)
    assert isinstance(s1, KalmanState)
    assert s1.n == 1 and int(s1.hits[0]) == 1
    with pytest.raises(ValueError, match="not after"):
        track_step(s2, [], 0.25, KALMAN)
    with pytest.raises(TypeError):
        track_step(s2, [], 0.5, NEAREST)


def test_params_validation() -> None:
    with pytest.raises(ValidationError):
        TrackerParams.model_validate({"kind": "kalman", "gate_m": 1.0})  # unknown field
    with pytest.raises(ValidationError, match="gate_min_m"):
        NearestParams(gate_min_m=1.5, gate_m=1.2)
    with pytest.raises(ValidationError, match="max_gate_m"):
        plain_kalman(gate="metric", gate_m=2.0, max_gate_m=1.2)
    p = TrackerParams.model_validate_json(TrackerParams(kind="nearest").model_dump_json())
    assert p == TrackerParams(kind="nearest")


def test_metric_gate_kind_tracks_too() -> None:
    params = TrackerParams(kind="kalman", kalman=plain_kalman(gate="metric", gate_m=0.5))
    outs = run(crossing(), params)
    assert {tr.id for o in outs for tr in o.tracks} == {1, 2}


def test_birth_exclusion_drops_fragments_next_to_a_confirmed_track() -> None:
    path = walker(12)
    frames = [[xy] for xy in path[:6]] + [[xy, (xy[0] + 0.4, xy[1] + 0.3)] for xy in path[6:]]
    plain = run(frames, KALMAN)
    assert max(tr.id for o in plain for tr in o.tracks) == 2  # the fragment became a track
    excl = TrackerParams(kind="kalman", kalman=plain_kalman(birth_exclusion_m=0.6))
    assert {tr.id for o in run(frames, excl) for tr in o.tracks} == {1}


def test_kalman_default_hides_later_coasting_and_reacquires_the_same_id() -> None:
    """Defaults: coasting rows are reported for misses 1-2, misses 3-4 keep the track hidden (not
    reported, not protected) with its ID, re-acquisition after 4 misses keeps the ID, and the
    5th consecutive miss retires it."""
    k_ = KALMAN.kalman
    assert (k_.max_misses, k_.report_max_misses, k_.reacquire_gate_m) == (4, 2, 1.2)
    path = walker(60, x0=-3.0, vx=0.4)
    frames: list[list[tuple[float, float]]] = [[path[k]] for k in range(10)]
    frames += [[]] * 4  # frames 10-13: misses 1..4
    frames += [[path[k]] for k in range(14, 20)]
    frames += [[]] * 5  # frames 20-24: misses 1..5
    frames += [[path[k]] for k in range(25, 28)]
    outs = run(frames, KALMAN)
    assert [tr.id for tr in outs[9].tracks] == [1]
    assert [(tr.status, tr.misses) for tr in outs[10].tracks + outs[11].tracks] == [
        ("coasting", 1), ("coasting", 2)
    ]
    assert len(outs[11].protected_xy) == 1
    for k in (12, 13):  # misses 3, 4: hidden
        assert outs[k].tracks == ()
        assert len(outs[k].protected_xy) == 0
    assert [(tr.id, tr.status) for tr in outs[14].tracks] == [(1, "confirmed")]
    assert outs[24].tracks == ()
    assert {tr.id for o in outs[25:] for tr in o.tracks} <= {2}  # retired: 1 never comes back
    assert 1 not in {tr.id for o in outs[25:] for tr in o.tracks}


def test_reacquire_gate_widens_the_cap_only_after_a_miss() -> None:
    """A walker that reappears 1.5 m from the coasted prediction after two misses (a turn in
    the gap) is re-acquired under reacquire_gate_m = 1.8 m, not under the plain 1.2 m cap."""
    path = walker(8, x0=-2.0, vx=0.4)
    x, y = path[-1]
    # two misses at 0.25 s; the coasted prediction moves on by ~0.2 m; it reappears 1.5 m aside
    frames = [[xy] for xy in path] + [[], [], [(x + 0.2, y + 1.5)], [(x + 0.3, y + 1.5)]]
    loose = plain_kalman(gate_chi2=100.0, accel_sigma=6.0)
    wide = TrackerParams(kind="kalman", kalman=loose.model_copy(update={"reacquire_gate_m": 1.8}))
    plain = TrackerParams(kind="kalman", kalman=loose.model_copy(update={"reacquire_gate_m": 1.2}))
    assert [(tr.id, tr.status) for tr in run(frames, wide)[10].tracks] == [(1, "confirmed")]
    assert [tr.status for tr in run(frames, plain)[10].tracks] == []  # hidden coast, no match


def test_merge_distance_retires_the_weaker_duplicate() -> None:
    """Two confirmed tracks on one walker (a split echo confirmed twice) are merged into the
    one with more hits once they come within merge_distance_m."""
    a = walker(20, x0=-2.0, vx=1.0)
    # a second echo 0.6 m aside, born 4 frames later, drifting onto the walker from frame 10
    frames: list[list[tuple[float, float]]] = [[a[k]] for k in range(4)]
    frames += [[a[k], (a[k][0], a[k][1] + max(0.6 - 0.1 * max(k - 9, 0), 0.05))] for k in range(4, 20)]
    plain = run(frames, KALMAN)
    assert {tr.id for tr in plain[-1].tracks} == {1, 2}
    merged = TrackerParams(kind="kalman", kalman=plain_kalman(merge_distance_m=0.3))
    outs = run(frames, merged)
    assert {tr.id for tr in outs[10].tracks} == {1, 2}
    assert {tr.id for tr in outs[-1].tracks} == {1}


def test_shared_detection_keeps_both_walkers_of_a_merged_blob() -> None:
    """Two walkers 0.4 m apart side by side; for 4 frames the detector sees one blob between
    them. With share_gate_m 0.5 the track left without a detection shares the blob's detection
    and stays reported as hit (no coasting, both IDs); without it one track coasts."""
    a = walker(16, x0=-2.0, y0=1.8, vx=0.6)
    b = walker(16, x0=-2.0, y0=2.2, vx=0.6)
    frames = [[a[k], b[k]] if not 8 <= k < 12 else [(a[k][0], 2.0)] for k in range(16)]
    base = plain_kalman(max_misses=6, min_displacement_m=0.3)
    plain = run(frames, TrackerParams(kalman=base))
    share = run(frames, TrackerParams(kalman=base.model_copy(update={"share_gate_m": 0.5})))
    assert [tr.status for tr in plain[9].tracks] == ["confirmed", "coasting"]
    assert len(plain[11].tracks) == 1  # the other one is hidden after its 3rd miss
    for k in range(8, 12):
        assert [(tr.status, tr.detection_index) for tr in share[k].tracks] == [
            ("confirmed", 0), ("confirmed", 0)
        ]
    ys = {tr.id: tr.y for tr in share[15].tracks}
    assert sorted(ys) == [1, 2] and abs(ys[1] - ys[2]) > 0.2  # they separate again, IDs kept


def test_shadowed_marks_tracks_behind_a_nearer_confirmed_track() -> None:
    def shadowed(xy: list[tuple[float, float]], ids: list[int], depth: float = 0.1) -> list[bool]:
        X = np.array([(x, y, 0.0, 0.0) for x, y in xy])
        return _shadowed(X, np.array(ids, dtype=np.int64), 0.25, depth).tolist()

    assert shadowed([(0.0, 1.0), (0.0, 2.0)], [1, 2]) == [False, True]  # straight behind
    assert shadowed([(0.6, 0.8), (1.2, 1.6)], [1, 2]) == [False, True]  # same bearing, 1 m further
    assert shadowed([(0.0, 1.0), (0.3, 2.0)], [1, 2]) == [False, False]  # 0.3 m off its line
    assert shadowed([(0.0, 1.0), (0.2, 2.0)], [1, 2]) == [False, True]  # 0.2 m off: inside
    assert shadowed([(0.0, 1.0), (0.0, 1.05)], [1, 2]) == [False, False]  # not deep enough
    assert shadowed([(0.0, 1.0), (0.0, 1.05)], [1, 2], depth=0.0) == [False, True]
    assert shadowed([(0.0, 1.0), (0.0, 2.0)], [0, 2]) == [False, False]  # tentatives cast none
    assert shadowed([(0.0, 1.0), (0.0, 2.0)], [1, 0]) == [False, False]  # ... and receive none
    assert shadowed([(0.0, 1.0), (0.0, 2.0), (0.0, 3.0)], [1, 2, 3]) == [False, True, True]
    assert shadowed([(0.0, 1.0)], [1], depth=0.0) == [False]  # never its own shadow


def test_shadowed_track_coasts_instead_of_sharing_the_occluders_echo() -> None:
    """A and B walk away from the sensor along the same line of sight, B 0.6 m behind A, so for
    frames 8-11 the sensor sees only A, whose echo centre leans 0.1 m towards B. Without
    shadows B's track shares A's detection (and is drawn towards A); with shadow_width_m it
    coasts and hides, A keeps its detection, and B's ID comes back when B is seen again."""
    n = 18
    a = [(0.3 + 0.03 * k, 1.0 + 0.15 * k) for k in range(n)]
    b = [(x * (1.0 + 0.6 / float(np.hypot(x, y))), y * (1.0 + 0.6 / float(np.hypot(x, y)))) for x, y in a]
    lean = [(x * (1.0 + 0.1 / float(np.hypot(x, y))), y * (1.0 + 0.1 / float(np.hypot(x, y)))) for x, y in a]
    frames = [[a[k], b[k]] if not 8 <= k < 12 else [lean[k]] for k in range(n)]
    base = plain_kalman(max_misses=6, min_displacement_m=0.3, share_gate_m=0.6)
    plain = run(frames, TrackerParams(kalman=base))
    shadow = run(frames, TrackerParams(kalman=base.model_copy(update={"shadow_width_m": 0.25})))
    before = ids_at(shadow[7])
    id_b = max(before, key=lambda i: before[i][1])
    assert ids_at(plain[7]) == before  # nothing differs before the shadow
    for k in range(8, 12):
        assert [(tr.status, tr.detection_index) for tr in plain[k].tracks] == [
            ("confirmed", 0), ("confirmed", 0)
        ]
        a_track = [tr for tr in shadow[k].tracks if tr.id != id_b]
        assert [(tr.status, tr.detection_index) for tr in a_track] == [("confirmed", 0)]
        b_track = [tr for tr in shadow[k].tracks if tr.id == id_b]
        assert all(tr.status == "coasting" for tr in b_track)
    assert len(shadow[10].tracks) == 1  # B hidden after its 3rd miss
    after = ids_at(shadow[13])
    assert set(after) == set(before)
    assert float(np.hypot(after[id_b][0] - b[13][0], after[id_b][1] - b[13][1])) < 0.15


@pytest.mark.parametrize(
    ("lean", "width", "penalty", "owner"),
    [
        (0.05, 0.0, 4.0, 2),  # no shadows: the nearer track (B, behind) takes it
        (0.05, 0.25, 4.0, 1),  # B is in A's shadow: the penalty hands it to A
        (0.05, 0.25, 0.0, 2),  # no penalty: B again (the rule is the penalty, not an order)
        (0.28, 0.25, 4.0, 2),  # B's own echo, outside A's gate: B takes it despite the shadow
    ],
)
def test_shadow_penalty_decides_a_contested_detection(
    lean: float, width: float, penalty: float, owner: int
) -> None:
    """A stands at (0, 1.2), B behind it at (0, 1.8); then one detection between them, `lean`
    metres nearer B than the midpoint."""
    prm = TrackerParams(
        kalman=plain_kalman(
            min_displacement_m=0.0, confirm_hits=2, share_gate_m=0.0,
            shadow_width_m=width, shadow_penalty=penalty,
        )
    )
    outs = run([[(0.0, 1.2), (0.0, 1.8)]] * 6 + [[(0.0, 1.5 + lean)]], prm)
    assert ids_at(outs[5]) == {1: pytest.approx((0.0, 1.2)), 2: pytest.approx((0.0, 1.8))}
    hit = [tr.id for tr in outs[-1].tracks if tr.detection_index == 0]
    assert hit == [owner]


def test_shadows_need_the_mahalanobis_gate() -> None:
    with pytest.raises(ValidationError, match="needs gate 'mahalanobis'"):
        plain_kalman(gate="metric", shadow_width_m=0.25)


def test_revival_gives_a_retired_id_back_to_the_walker_who_returns() -> None:
    """A walker vanishes for 10 frames (2.5 s, longer than max_misses) and reappears 0.9 m on:
    without revival it is a new ID 2; with revive_s 4 the new confirmation gets ID 1 back. A
    walker appearing 3 m away gets a new ID either way."""
    path = walker(40, x0=-2.5, vx=0.3)
    frames: list[list[tuple[float, float]]] = [[path[k]] for k in range(12)]
    frames += [[] for _ in range(10)]
    frames += [[path[k]] for k in range(22, 32)]
    frames += [[path[k], (path[k][0] + 3.0, 1.0 + 0.3 * (k - 32))] for k in range(32, 40)]
    base = plain_kalman(max_misses=4, min_displacement_m=0.3)
    plain = run(frames, TrackerParams(kalman=base))
    rev = run(frames, TrackerParams(kalman=base.model_copy(update={"revive_s": 4.0})))
    assert {tr.id for o in plain[22:32] for tr in o.tracks} == {2}
    assert {tr.id for o in rev[22:32] for tr in o.tracks} == {1}
    assert {tr.id for tr in rev[-1].tracks} == {1, 2}  # the far newcomer is a new ID
    short = run(frames, TrackerParams(kalman=base.model_copy(update={"revive_s": 1.0})))
    assert {tr.id for o in short[22:32] for tr in o.tracks} == {2}  # remembered too briefly


def test_handover_moves_the_id_from_a_stuck_track_to_the_walker() -> None:
    """A track stuck on a static echo at (0, 3) while a walker walks off from next to it: with
    handover_m 0.8 the walker's new track takes ID 1 and the stuck one is retired."""
    stuck = [(0.0, 3.0)] * 30
    frames: list[list[tuple[float, float]]] = [
        [(-1.5 + 0.25 * k, 3.0)] for k in range(6)
    ]  # a walker arrives at the echo (its track: ID 1) ...
    frames += [[stuck[k]] for k in range(6, 14)]  # ... the track sits on the echo ...
    off = walker(12, x0=0.3, y0=3.0, vx=0.0, vy=-1.0)
    frames += [[stuck[k], off[k - 14]] for k in range(14, 26)]  # ... the walker walks off
    base = plain_kalman(max_misses=4, min_displacement_m=0.3)
    plain = run(frames, TrackerParams(kalman=base))
    ho = run(frames, TrackerParams(kalman=base.model_copy(update={"handover_m": 0.8})))
    assert {tr.id: round(tr.x, 1) for tr in plain[-1].tracks} == {1: 0.0, 2: 0.3}
    last = ho[-1].tracks
    assert [tr.id for tr in last] == [1] and last[0].y < 1.0


def test_report_position_detection_reports_the_detection_when_hit() -> None:
    frames = [[(x, 2.0 + (0.1 if k % 2 else -0.1))] for k, (x, _) in enumerate(walker(12))]
    post = run(frames, TrackerParams(kalman=plain_kalman(min_displacement_m=0.3)))
    dets = run(frames, TrackerParams(kalman=plain_kalman(min_displacement_m=0.3,
                                                         report_position="detection")))
    assert [round(tr.y, 6) for tr in dets[-1].tracks] == [2.1]
    assert abs(post[-1].tracks[0].y - 2.0) < 0.1  # the posterior smooths the zig-zag
    assert [tr.x for tr in dets[-1].tracks] == [frames[-1][0][0]]


def test_static_min_points_retires_a_slow_track_on_small_detections() -> None:
    """A walker (1500-pixel detections) stops; a second track sits still on 300-pixel
    detections (a protected sliver of a static echo). With static_min_points 500 the still
    small one is retired once it is slow; the standing walker keeps its ID."""
    from pipeline.detect.types import Detection, MetreBox

    def d(x: float, y: float, n: int) -> Detection:
        return Detection(x=x, y=y, n_points=n, extent_m=0.3,
                         box_m=MetreBox(x - 0.15, y - 0.15, x + 0.15, y + 0.15))

    walk = [(-2.0 + 0.25 * k, 1.5) for k in range(8)] + [(-0.25, 1.5)] * 16
    sliver = [(1.0 - 0.25 * k, 3.0) for k in range(4)] + [(0.0, 3.0)] * 20
    params = {v: TrackerParams(kalman=plain_kalman(min_displacement_m=0.3, static_min_points=v))
              for v in (0, 500)}
    res: dict[int, list[set[int]]] = {}
    for v, prm in params.items():
        state = init_track_state(prm)
        res[v] = []
        for k in range(24):
            state, out = track_step(
                state, [d(*walk[k], 1500), d(*sliver[k], 300)], 0.25 * k, prm
            )
            res[v].append({tr.id for tr in out.tracks})
    assert res[0][-1] == {1, 2}  # without the rule both survive
    assert res[500][-1] == {1}  # the walker (ID 1, confirmed first) stays, the sliver is gone
    assert 2 in set().union(*res[500][:8])  # the sliver was a track while it moved


def test_tuned_profile_keeps_a_far_walker_who_stops() -> None:
    """A far walker's echo is small (400 pixels) but live (liveness 8). It walks for 2 s, stands
    for 3 s and walks on: the tuned profile (static_min_points 0; with the old 500 the slow
    track was retired the moment it stopped) keeps one ID for the whole walk, reported in every
    frame after confirmation; with static_min_points 500 the walker loses its ID when it stops."""
    from pipeline.detect.profiles import load_profile
    from pipeline.detect.types import MetreBox

    tuned = load_profile("tracking_tuned").tracker
    assert tuned.kalman.static_min_points == 0
    xs = [-1.0 + 0.25 * k for k in range(8)] + [1.0] * 12 + [1.0 + 0.25 * k for k in range(1, 9)]

    def frames() -> list[list[Detection]]:
        return [[Detection(x=x, y=2.6, n_points=400, extent_m=0.3, liveness=8.0,
                           box_m=MetreBox(x - 0.15, 2.45, x + 0.15, 2.75))] for x in xs]

    got = _ids_per_frame(tuned, frames())
    assert all(ids == {1} for ids in got[3:])
    kal = tuned.kalman.model_copy(update={"static_min_points": 500})
    old = tuned.model_copy(update={"kalman": kal})
    got_old = _ids_per_frame(old, frames())
    assert any(ids == set() for ids in got_old[8:20])  # gone while it stands


def _live(x: float, y: float, liveness: float, band: str = "blue") -> Detection:
    from pipeline.detect.types import MetreBox

    return Detection(x=x, y=y, n_points=1000, extent_m=0.4,
                     box_m=MetreBox(x - 0.2, y - 0.2, x + 0.2, y + 0.2),
                     band="red" if band == "red" else "blue", liveness=liveness)


def _ids_per_frame(prm: TrackerParams, frames: list[list[Detection]]) -> list[set[int]]:
    state = init_track_state(prm)
    got: list[set[int]] = []
    for k, dets in enumerate(frames):
        state, out = track_step(state, dets, 0.25 * k, prm)
        got.append({tr.id for tr in out.tracks})
    return got


def test_live_standing_echo_is_confirmed_without_moving_and_a_static_one_is_not() -> None:
    """A standing walker (echo liveness 20, never moves) gets an ID on its 6th hit with
    live_confirm_level 15; a static echo (liveness 2) never does; with the rule off neither does
    (the min_displacement_m rule). Once confirmed, the track's protection disc turns the echo
    blue in the pipeline, so the script switches it to the blue band then."""
    live_on = TrackerParams(kalman=plain_kalman(live_confirm_level=15.0, live_confirm_hits=6))
    standing = [[_live(0.5, 2.0, 20.0, "red" if k < 6 else "blue")] for k in range(10)]
    static = [[_live(0.5, 2.0, 2.0, "red")] for _ in range(10)]
    got = _ids_per_frame(live_on, standing)
    assert got[:5] == [set()] * 5 and got[5:] == [{1}] * 5
    assert _ids_per_frame(live_on, static) == [set()] * 10
    assert _ids_per_frame(KALMAN, standing) == [set()] * 10


def test_live_floor_blocks_dead_tentatives_and_retires_static_locks() -> None:
    """live_floor 5: a moving tentative whose echo is dead (liveness 1, clutter sliding along
    an arc) never gets an ID; a confirmed walker that stops keeps its ID while its echo stays
    live (20) and is retired once it is slow and the echo has gone dead (a track holding a
    static echo blue with its own protection disc)."""
    floor = TrackerParams(kalman=plain_kalman(min_displacement_m=0.3, live_floor=5.0))
    slide = [[_live(-1.0 + 0.1 * k, 2.0, 1.0)] for k in range(12)]
    assert _ids_per_frame(floor, slide) == [set()] * 12
    assert _ids_per_frame(KALMAN, slide)[-1] == {1}  # without the floor it gets an ID
    walk = [(-2.0 + 0.25 * k, 1.5) for k in range(8)] + [(-0.25, 1.5)] * 24
    alive = [[_live(x, y, 20.0)] for x, y in walk]
    dead = [[_live(x, y, 20.0 if k < 8 else 1.0)] for k, (x, y) in enumerate(walk)]
    assert _ids_per_frame(floor, alive)[-1] == {1}
    got = _ids_per_frame(floor, dead)
    assert got[8] == {1} and got[-1] == set()
    assert _ids_per_frame(KALMAN, dead)[-1] == {1}  # without the floor it stays


def test_red_detections_never_update_a_confirmed_track() -> None:
    """A confirmed walker stops where a live red detection sits: with red_for_tentatives_only
    (default) the track does not take it (it coasts, then retires, and the red detection starts
    its own tentative); with the flag off it takes it and keeps its ID."""
    walk = [[_live(-2.0 + 0.25 * k, 1.5, 20.0)] for k in range(8)]
    red = [[_live(-0.25, 1.5, 20.0, "red")] for _ in range(4)]
    only = TrackerParams(kalman=plain_kalman(max_misses=1, report_max_misses=1))
    anyb = TrackerParams(kalman=plain_kalman(max_misses=1, report_max_misses=1,
                                             red_for_tentatives_only=False))
    state = init_track_state(only)
    outs = []
    for k, dets in enumerate(walk + red):
        state, out = track_step(state, dets, 0.25 * k, only)
        outs.append(out)
    assert [tr.status for tr in outs[8].tracks] == ["coasting"]
    assert outs[-1].tracks == () and len(outs[-1].tentative_xy) == 1
    got = _ids_per_frame(anyb, walk + red)
    assert got[-1] == {1}


def test_nearest_ignores_red_detections() -> None:
    """The dissertation's tracker associates blue candidates only: a live red detection never
    starts or feeds a nearest track."""
    red = [[_live(0.5 + 0.2 * k, 2.0, 20.0, "red")] for k in range(6)]
    blue = [[_live(0.5 + 0.2 * k, 2.0, 20.0)] for k in range(6)]
    assert _ids_per_frame(NEAREST, red) == [set()] * 6
    assert _ids_per_frame(NEAREST, blue)[-1] == {1}
