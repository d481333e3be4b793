"""The committed sample sessions are reproduced by their documented command: byte for byte on
one machine, and to the decoded pixel within one gray level across machines and versions."""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np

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


#: A re-render on another machine may move a few pixels by one gray level: the simulator's
#: float32 sums run in numpy's OpenBLAS, whose kernel (and so the summation order) depends on
#: the CPU, and a pixel whose display value lies within a rounding step of a level boundary
#: flips. (The committed lab frames are byte-identical to a render with OPENBLAS_CORETYPE=
#: Sandybridge and differ at one pixel of frame 4 with the Zen/Haswell kernel, whatever the
#: numpy (2.3.5, 2.4.6) and OpenCV (4.14, 5.0, 5.1) versions.) Anything more is a real change.
PIXEL_TOL = 1  # gray levels
MAX_MOVED_SHARE = 1e-3  # of a frame's pixels, each by at most PIXEL_TOL


def _versions() -> str:
    blas = ""
    try:
        from threadpoolctl import threadpool_info

        blas = ", ".join(
            f"{i.get('internal_api')} {i.get('version')} ({i.get('architecture')})" for i in threadpool_info()
            if i.get("user_api") == "blas"
        )
    except ImportError:
        pass
    return f"numpy {np.__version__}, opencv {cv2.__version__}" + (f", {blas}" if blas else "")


def _decode(path: Path) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(path.read_bytes(), np.uint8), cv2.IMREAD_UNCHANGED)
    assert img is not None, f"{path} does not decode"
    return img


def test_committed_lab_session_matches_a_rerender(tmp_path: Path) -> None:
    """The first frames of the committed lab session against a fresh render of the same scene,
    duration and seed through the same code path (`SAMPLES`, `simulate_session`): whatever the
    scene holds, the committed files must be what the documented command makes. Same bytes,
    or the same decoded pixels within ``PIXEL_TOL`` on at most ``MAX_MOVED_SHARE`` of each
    frame; ground truth equal to its printed precision."""
    seconds, seed = _spec("lab")
    n = 4
    simulate_session(load_scene("lab"), seconds, seed, tmp_path / "lab", only_first=n)
    fresh = sorted((tmp_path / "lab" / "frames").glob("*.png"))
    committed = sorted((SAMPLE_DIR / "lab" / "frames").glob("*.png"))[:n]
    assert [p.name for p in fresh] == [p.name for p in committed]
    redo = "re-render with `python -m pipeline.sim.samples` if the simulator changed on purpose"
    for f, c in zip(fresh, committed, strict=True):
        if f.read_bytes() == c.read_bytes():
            continue
        a, b = _decode(f), _decode(c)
        assert a.shape == b.shape and a.dtype == b.dtype, f"{c.name}: {a.shape} {a.dtype} vs {b.shape} {b.dtype}; {redo}"
        diff = np.abs(a.astype(np.int16) - b.astype(np.int16))
        moved = int(np.count_nonzero(diff))
        assert diff.max() <= PIXEL_TOL and moved <= MAX_MOVED_SHARE * diff.size, (
            f"{c.name} differs from a re-render beyond the tolerance: {moved} pixels moved, by up "
            f"to {int(diff.max())} gray levels (allowed: {PIXEL_TOL} level on "
            f"{int(MAX_MOVED_SHARE * diff.size)} pixels) under {_versions()}; {redo}"
        )
    with (tmp_path / "lab" / "ground_truth.csv").open() as fh:
        fresh_rows = list(csv.reader(fh))
    with (SAMPLE_DIR / "lab" / "ground_truth.csv").open() as fh:
        committed_rows = [r for r in csv.reader(fh)][: len(fresh_rows)]
    assert fresh_rows[0] == committed_rows[0] and len(fresh_rows) == len(committed_rows) > 1
    for got, want in zip(fresh_rows[1:], committed_rows[1:], strict=True):
        # frame, id, visible exact; t, x, y, vx, vy to one unit of their printed last digit
        assert [got[i] for i in (0, 2, 7)] == [want[i] for i in (0, 2, 7)], (got, want, _versions())
        np.testing.assert_allclose(
            [float(v) for v in got[1:2] + got[3:7]], [float(v) for v in want[1:2] + want[3:7]],
            rtol=0, atol=1.01e-4, err_msg=f"ground truth differs from a re-render under {_versions()}; {redo}",
        )
