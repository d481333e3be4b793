"""The real-motion dataset builder (`pipeline.predict.realdata`), with known answers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.predict.dataset import TrackDataError
from pipeline.predict.realdata import (
    FOV_X,
    FOV_Y,
    Person,
    WindowConfig,
    degrade,
    load_split,
    make_windows,
    read_ucy,
    resample,
    split_people,
)


def straight(key: str = "p", v: tuple[float, float] = (1.0, 0.5), seconds: float = 30.0) -> Person:
    t = np.arange(0.0, seconds, 0.4)
    return Person(key, t, 5.0 + v[0] * t, 2.0 + v[1] * t)


def test_read_ucy_and_bad_rows(tmp_path: Path) -> None:
    f = tmp_path / "a.txt"
    f.write_text("0 1 1.0 2.0\n10 1 1.4 2.0\n10 2 0.0 0.0\n20 1 1.8 2.0\n")
    ppl = read_ucy(f)
    assert [p.key for p in ppl] == ["a:1", "a:2"]
    assert np.allclose(ppl[0].t, [0.0, 0.4, 0.8])  # frame step 10 = 0.4 s at 2.5 Hz
    f.write_text("0 1 1.0 2.0\n10 1 x 2.0\n")
    with pytest.raises(TrackDataError, match=r"a.txt:2: x 'x' is not a number"):
        read_ucy(f)
    f.write_text("0 1 1.0\n")
    with pytest.raises(TrackDataError, match=r"a.txt:1: 3 fields, expected 4"):
        read_ucy(f)


def test_split_is_by_person_and_time() -> None:
    tr, va = load_split()
    assert len(tr) > 300 and len(va) > 50
    assert not {p.key for p in tr} & {p.key for p in va}
    for f in ("crowds_zara03", "students001"):
        last_train = max(p.t[-1] for p in tr if p.key.startswith(f))
        first_val = min(p.t[0] for p in va if p.key.startswith(f))
        assert last_train < first_val
    a = Person("a", np.array([0.0, 1.0]), np.zeros(2), np.zeros(2))
    b = Person("b", np.array([5.0, 9.0]), np.zeros(2), np.zeros(2))
    c = Person("c", np.array([7.0, 10.0]), np.zeros(2), np.zeros(2))  # straddles the 80 % cut
    assert [[p.key for p in s] for s in split_people([a, b, c])] == [["a"], []]


def test_resample_reproduces_a_straight_line() -> None:
    p = straight()
    tq = np.linspace(0.0, 29.0, 301)
    x, y = resample(p, tq)
    assert np.allclose(x, 5.0 + tq) and np.allclose(y, 2.0 + 0.5 * tq)


def test_windows_lie_in_the_field_of_view_and_labels_are_the_true_future() -> None:
    rng = np.random.default_rng(0)
    v = np.hypot(1.0, 0.5)
    tracks = make_windows([straight(v=(1.0, 0.5))] * 20, WindowConfig(rate_hz=(4.0, 5.0), jitter_s=0.02), rng)
    assert len(tracks) >= 20
    for tr in tracks:
        assert (tr.x >= FOV_X[0]).all() and (tr.x <= FOV_X[1]).all()
        assert (tr.y >= FOV_Y[0]).all() and (tr.y <= FOV_Y[1]).all()
        lab = np.isfinite(tr.x_1s)
        # rigid transform of a 1.118 m/s straight walk: the label is 1.118 m ahead on the line
        assert np.allclose(np.hypot(tr.x_1s[lab] - tr.x[lab], tr.y_1s[lab] - tr.y[lab]), v)
        assert (np.diff(tr.t) > 0).all()
        # labelled exactly where the track lasts 1 s more
        assert np.array_equal(lab, tr.t + 1.0 <= tr.t[-1] + 1e-9)
        steps = np.hypot(np.diff(tr.x), np.diff(tr.y)) / np.diff(tr.t)
        assert np.allclose(steps, v)


def test_degradations_have_the_configured_size_and_are_seeded() -> None:
    tracks = make_windows([straight(seconds=200.0)] * 5, WindowConfig(windows_per_10s=3.0), np.random.default_rng(1))
    cfg = WindowConfig(noise_m=(0.1, 0.1), drop=(0.2, 0.2))
    tab = degrade(tracks, cfg, np.random.default_rng(2))
    n_clean = sum(tr.t.shape[0] for tr in tracks)
    assert len(tab) / n_clean == pytest.approx(0.8, abs=0.03)
    clean = degrade(tracks, WindowConfig(), np.random.default_rng(2))
    # same rows' labels; noise = difference to the clean positions of the kept rows
    key = {(i, round(t, 9)): (x, y) for i, t, x, y in zip(clean.ids, clean.t.tolist(), clean.x.tolist(), clean.y.tolist(), strict=True)}
    d = np.array([np.subtract((x, y), key[(i, round(t, 9))]) for i, t, x, y in zip(tab.ids, tab.t.tolist(), tab.x.tolist(), tab.y.tolist(), strict=True)])
    assert d.std(axis=0) == pytest.approx([0.1, 0.1], rel=0.1)
    again = degrade(tracks, cfg, np.random.default_rng(2))
    assert np.array_equal(again.x, tab.x)


def test_written_csv_reads_back_with_its_labels(tmp_path: Path) -> None:
    from pipeline.predict.dataset import read_tracks_csv, targets_of
    from pipeline.predict.realdata import write_table

    tracks = make_windows([straight()] * 3, WindowConfig(), np.random.default_rng(3))
    tab = degrade(tracks, WindowConfig(noise_m=(0.05, 0.05)), np.random.default_rng(4))
    write_table(tab, tmp_path / "d.csv")
    back = read_tracks_csv(tmp_path / "d.csv")
    t1, _ = targets_of(back)
    assert len(back) == len(tab)
    assert np.allclose(t1, np.stack([tab.targets["x_1s"], tab.targets["y_1s"]], axis=1), atol=1e-4, equal_nan=True)
