"""The committed sample sessions are reproduced exactly by their documented command."""

from __future__ import annotations

import csv
from pathlib import Path

from pipeline.sim.samples import REPO, SAMPLES
from pipeline.sim.scenes import load_scene
from pipeline.sim.session import simulate_session

SAMPLE_DIR = REPO / "sample_sessions"


def _spec(name: str) -> tuple[float, int]:
    for n, seconds, seed in SAMPLES:
        if n == name:
            return seconds, seed
    raise KeyError(name)


def test_samples_are_all_committed_and_small() -> None:
    total = 0
    for name, seconds, _seed in SAMPLES:
        d = SAMPLE_DIR / name
        frames = sorted((d / "frames").glob("*.png"))
        assert len(frames) == round(seconds * 4)
        assert (d / "ground_truth.csv").is_file() and (d / "session.json").is_file()
        total += sum(p.stat().st_size for p in d.rglob("*") if p.is_file())
    assert total <= 30 * 1024 * 1024
    assert len(sorted((SAMPLE_DIR / "lab" / "frames").glob("*.png"))) == 480


def test_short_regeneration_is_byte_identical(tmp_path: Path) -> None:
    seconds, seed = _spec("stop_and_go")
    sc = load_scene("stop_and_go")
    for d in ("a", "b"):
        simulate_session(sc, seconds, seed, tmp_path / d, only_first=3)
    a = {p.name: p.read_bytes() for p in (tmp_path / "a" / "frames").glob("*.png")}
    b = {p.name: p.read_bytes() for p in (tmp_path / "b" / "frames").glob("*.png")}
    assert len(a) == 3 and a == b


def test_committed_lab_session_matches_a_rerender(tmp_path: Path) -> None:
    seconds, seed = _spec("lab")
    n = 4
    simulate_session(load_scene("lab"), seconds, seed, tmp_path / "lab", only_first=n)
    fresh = sorted((tmp_path / "lab" / "frames").glob("*.png"))
    committed = sorted((SAMPLE_DIR / "lab" / "frames").glob("*.png"))[:n]
    assert [p.name for p in fresh] == [p.name for p in committed]
    for f, c in zip(fresh, committed, strict=True):
        assert f.read_bytes() == c.read_bytes(), f"{c.name} differs from a re-render: run python -m pipeline.sim.samples"
    with (tmp_path / "lab" / "ground_truth.csv").open() as fh:
        fresh_rows = list(csv.reader(fh))
    with (SAMPLE_DIR / "lab" / "ground_truth.csv").open() as fh:
        committed_rows = [r for r in csv.reader(fh)][: len(fresh_rows)]
    assert fresh_rows == committed_rows
