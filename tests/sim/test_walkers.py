"""Social-force walkers: bounded dynamics, slowing before a stop, avoidance, queues (known answers)."""

from __future__ import annotations

import numpy as np

from pipeline.sim.walkers import Goal, Plan, WalkerModel, simulate_walkers

PRM = WalkerModel()


def _vel(t: np.ndarray, xy: np.ndarray) -> np.ndarray:
    return np.diff(xy, axis=0) / np.diff(t)[:, None]


def test_a_walker_crosses_with_bounded_acceleration_and_turn_rate() -> None:
    plans = [Plan(0.0, (-3.5, 1.0), 1.2, (Goal(0.0, 3.0, "pass"), Goal(3.5, 1.0, "exit")))]
    (t, xy), = simulate_walkers(plans, 20.0, PRM, np.random.default_rng(0))
    assert t[0] == 0.0 and t[-1] < 20.0  # left through the exit before the end
    assert np.hypot(*(xy[-1] - [3.5, 1.0])) < 0.25
    v = _vel(t, xy)
    acc = np.hypot(*np.diff(v, axis=0).T) / PRM.dt_s
    assert acc.max() <= PRM.max_accel + 1e-6
    sp = np.hypot(*v.T)
    h = np.arctan2(v[:, 1], v[:, 0])
    dh = np.abs((np.diff(h) + np.pi) % (2 * np.pi) - np.pi)
    moving = sp[:-1] > 0.3
    assert np.degrees(dh[moving]).max() <= PRM.max_turn_deg_s * PRM.dt_s + 1e-6
    assert sp.max() <= PRM.max_speed_factor * 1.2 + 1e-9


def test_a_walker_slows_down_before_a_stop_and_pauses_there() -> None:
    plans = [Plan(0.0, (-2.0, 2.0), 1.2, (Goal(1.0, 2.0, "stop", 3.0), Goal(1.0, 4.5, "exit")))]
    (t, xy), = simulate_walkers(plans, 15.0, PRM, np.random.default_rng(1))
    sp = np.hypot(*_vel(t, xy).T)
    d = np.hypot(xy[:-1, 0] - 1.0, xy[:-1, 1] - 2.0)
    # standing within arrive_m of the goal for about the pause (3 s)
    still = (sp < 0.02) & (d < PRM.arrive_m + 0.02)
    assert 2.5 <= still.sum() * PRM.dt_s <= 3.2
    first_still = int(np.argmax(still))
    # over the last metre before the stop the speed only goes down, to well below walking pace
    approach = np.flatnonzero((d > 0.15) & (d < 1.0) & (np.arange(d.size) < first_still))
    assert np.all(np.diff(sp[approach]) <= 1e-6)
    assert sp[approach[0]] > 2 * sp[approach[-1]]


def test_head_on_walkers_step_aside_to_their_right_and_keep_their_distance() -> None:
    plans = [
        Plan(0.0, (-3.0, 2.0), 1.1, (Goal(3.5, 2.0, "exit"),)),
        Plan(0.0, (3.0, 2.0), 1.1, (Goal(-3.5, 2.0, "exit"),)),
    ]
    (ta, a), (tb, b) = simulate_walkers(plans, 12.0, PRM, np.random.default_rng(2))
    n = min(a.shape[0], b.shape[0])
    gap = np.hypot(*(a[:n] - b[:n]).T)
    assert gap.min() >= 0.45
    k = int(np.argmin(gap))
    # walking +x, the right is -y; walking -x, the right is +y
    assert a[k, 1] < 2.0 - 0.1 and b[k, 1] > 2.0 + 0.1


def test_a_queue_waits_behind_the_one_being_served_then_moves_up() -> None:
    q = (0.0, -0.6)
    plans = [
        Plan(0.0, (0.0, 1.0), 1.0, (Goal(0.0, 3.0, "queue", 6.0, 0, q), Goal(3.5, 3.0, "exit"))),
        Plan(1.0, (-1.0, 0.5), 1.0, (Goal(0.0, 3.0, "queue", 2.0, 0, q), Goal(3.5, 3.0, "exit"))),
    ]
    (ta, a), (tb, b) = simulate_walkers(plans, 25.0, PRM, np.random.default_rng(3))

    def at(t: np.ndarray, xy: np.ndarray, s: float) -> np.ndarray:
        return xy[int(np.argmin(np.abs(t - s)))]

    # at 6 s the first is served at the head, the second waits one step behind it
    assert np.hypot(*(at(ta, a, 6.0) - [0.0, 3.0])) < 0.2
    assert np.hypot(*(at(tb, b, 6.0) - [0.0, 2.4])) < 0.35
    # once the first has left, the second moves up to the head and is served there
    served = np.hypot(b[:, 0], b[:, 1] - 3.0) < 0.2
    assert served.any() and tb[int(np.argmax(served))] > ta[int(np.argmin(np.abs(ta - 6.0)))]


def test_same_seed_same_paths_different_seed_different_sway() -> None:
    plans = [Plan(0.0, (-3.0, 1.0), 1.0, (Goal(3.5, 3.0, "exit"),))]
    a = simulate_walkers(plans, 10.0, PRM, np.random.default_rng(7))
    b = simulate_walkers(plans, 10.0, PRM, np.random.default_rng(7))
    c = simulate_walkers(plans, 10.0, PRM, np.random.default_rng(8))
    assert np.array_equal(a[0][1], b[0][1])
    n = min(a[0][1].shape[0], c[0][1].shape[0])
    assert not np.array_equal(a[0][1][:n], c[0][1][:n])
