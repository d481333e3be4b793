"""Labels objective: labels made on one run score a new run whose track IDs differ."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.tune.labels import load_labels, score_labels

FRAME_T = np.round(np.arange(40) * 0.25, 4)  # a 10 s session at 4 Hz


def _walker(tid: int, x0: float, y: float, vx: float, frames: range) -> list[dict[str, float]]:
    return [{"t": FRAME_T[f], "id": tid, "x": x0 + vx * FRAME_T[f], "y": y} for f in frames]


def _run_a() -> pd.DataFrame:
    """The labelled run: two walkers (IDs 1, 2) and a static reflector track (ID 3)."""
    rows = (
        _walker(1, -2.5, 1.5, 0.5, range(0, 40))
        + _walker(2, 2.5, 2.8, -0.5, range(4, 36))
        + _walker(3, 0.0, 3.4, 0.0, range(10, 30))
    )
    return pd.DataFrame(rows)


def _write_labels(tmp_path: Path, run: pd.DataFrame, labels: dict[int, str]) -> Path:
    df = run.assign(label=run["id"].map(labels).fillna(""))
    p = tmp_path / "labels.csv"
    df[["t", "id", "x", "y", "label"]].to_csv(p, index=False, float_format="%.4f")
    return p


def test_labels_survive_a_rerun_with_new_ids(tmp_path: Path) -> None:
    run_a = _run_a()
    labels = load_labels(_write_labels(tmp_path, run_a, {1: "pedestrian", 2: "pedestrian", 3: "noise"}))
    assert (labels.n_pedestrian_ids, labels.n_noise_ids) == (2, 1)

    # the labelled run itself: pedestrians tracked perfectly, one of its three IDs is noise
    same = score_labels(run_a, FRAME_T, labels)
    assert same.hota == pytest.approx(1.0) and same.idf1 == pytest.approx(1.0)
    assert (same.noise_ids, same.scored_ids) == (1, 3)

    # a re-run with other params: every ID renumbered, positions off by 2 cm: the same answer
    rng = np.random.default_rng(0)
    run_b = run_a.assign(id=run_a["id"] + 40, x=run_a["x"] + rng.uniform(-0.02, 0.02, len(run_a)))
    b = score_labels(run_b, FRAME_T, labels)
    assert b.idf1 == pytest.approx(1.0) and b.hota == pytest.approx(1.0)
    assert (b.noise_ids, b.scored_ids, b.noise_id_share) == (1, 3, pytest.approx(1 / 3))

    # a re-run that no longer tracks the reflector: no noise left, pedestrians unchanged
    c = score_labels(run_b[run_b["id"] != 43], FRAME_T, labels)
    assert (c.noise_ids, c.noise_id_share, c.hota) == (0, 0.0, pytest.approx(b.hota))

    # the reflector seen a frame later and 20 cm off (a noise region is a disc over +-1 s)
    late = run_b.assign(t=np.where(run_b["id"] == 43, run_b["t"] + 0.25, run_b["t"]),
                        y=np.where(run_b["id"] == 43, run_b["y"] + 0.2, run_b["y"]))
    assert score_labels(late, FRAME_T, labels).noise_ids == 1

    # a track where nobody labelled anything is not scored (neither reward nor penalty)
    extra = pd.DataFrame(_walker(99, -2.0, 0.6, 0.0, range(0, 20)))
    d = score_labels(pd.concat([run_b, extra]), FRAME_T, labels)
    assert (d.hota, d.noise_ids, d.scored_ids) == (pytest.approx(b.hota), 1, 3)
    assert d.unscored_rows == 20

    # walker 1 split into two IDs half-way: identity is worse, detection is not
    split = run_b.copy()
    split.loc[(split["id"] == 41) & (split["t"] >= 5.0), "id"] = 77
    e = score_labels(split, FRAME_T, labels)
    assert e.idf1 < b.idf1 - 0.1 and e.hota < b.hota

    # a run that lost walker 2: recall (and so HOTA) drops
    f = score_labels(run_b[run_b["id"] != 42], FRAME_T, labels)
    assert f.hota < b.hota - 0.2


def test_unsure_and_empty_labels_count_for_nothing(tmp_path: Path) -> None:
    run_a = _run_a()
    labels = load_labels(_write_labels(tmp_path, run_a, {1: "pedestrian", 2: "unsure"}))
    s = score_labels(run_a, FRAME_T, labels)
    assert s.hota == pytest.approx(1.0)
    assert (s.scored_ids, s.noise_ids) == (1, 0)


def test_bad_labels_files_are_refused(tmp_path: Path) -> None:
    p = tmp_path / "l.csv"
    p.write_text("t,id,x,y,label\n0.0,1,0.5,1.0,pedestrian\n0.25,1,0.5,1.0,walker\n")
    with pytest.raises(ValueError, match=r"l.csv: line 3: column 'label' is 'walker'"):
        load_labels(p)
    p.write_text("t,id,x,label\n0.0,1,0.5,noise\n")
    with pytest.raises(ValueError, match=r"missing column\(s\) y"):
        load_labels(p)
    p.write_text("t,id,x,y,label\n0.0,1,0.5,1.0,unsure\n")
    with pytest.raises(ValueError, match="no row is labelled pedestrian or noise"):
        load_labels(p)
    # labels of another recording (times outside this session) are refused
    p.write_text("t,id,x,y,label\n100.0,1,0.5,1.0,pedestrian\n100.25,1,0.5,1.0,pedestrian\n")
    with pytest.raises(ValueError, match="only 0 of 2 pedestrian/noise rows fall on a frame"):
        score_labels(_run_a(), FRAME_T, load_labels(p))
