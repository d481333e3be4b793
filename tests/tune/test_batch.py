"""``batch``: many sessions, one task each; a bad session is reported and the others finish."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from pipeline.batch import output_names, run_batch
from pipeline.cli import main
from pipeline.config import Params

from .conftest import SAMPLES


def batch_sessions(root: Path) -> list[Path]:
    """Two good sessions (the first 12 frames of two samples, with their ground truth) and a
    bad one (a frame that is not a PNG) between them."""
    out: list[Path] = []
    for name in ("lab", "bad", "corridor"):
        s = root / name
        (s / "frames").mkdir(parents=True)
        if name == "bad":
            (s / "frames" / "a.png").write_bytes(b"not a png at all")
        else:
            for f in sorted((SAMPLES / name / "frames").glob("*.png"))[:12]:
                (s / "frames" / f.name).symlink_to(f)
            (s / "ground_truth.csv").symlink_to(SAMPLES / name / "ground_truth.csv")
            (s / "session.json").symlink_to(SAMPLES / name / "session.json")
        out.append(s)
    return out


def check_rows(rows: list, out: Path) -> None:  # type: ignore[type-arg]
    assert [(Path(r.session).name, r.status) for r in rows] == [("lab", "ok"), ("bad", "failed"), ("corridor", "ok")]
    assert "a.png" in rows[1].error
    for r in (rows[0], rows[2]):
        assert r.frames == 12 and r.hota is not None and 0.0 <= r.hota <= 1.0
        assert (Path(r.out) / "tracks.csv").is_file() and (Path(r.out) / "summary.json").is_file()
    assert not (out / "bad" / "tracks.csv").exists()
    summary = pd.read_csv(out / "batch_summary.csv")
    assert list(summary["status"]) == ["ok", "failed", "ok"]


def test_batch_in_process_reports_the_bad_session(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sessions = batch_sessions(tmp_path / "in")
    seen: list[tuple[str, int, int]] = []
    params = Params.model_validate({"predictor": {"kind": "cv"}})
    rows = run_batch(sessions, params, tmp_path / "out", limit=12,
                     progress=lambda r, k, n: seen.append((r.status, k, n)))
    check_rows(rows, tmp_path / "out")
    assert seen == [("ok", 1, 3), ("failed", 2, 3), ("ok", 3, 3)]

    (tmp_path / "p.json").write_text(params.model_dump_json())
    code = main(["batch", *map(str, sessions), "--params", str(tmp_path / "p.json"), "--out", str(tmp_path / "cli"), "--limit", "12"])
    assert code == 1  # one session failed
    cap = capsys.readouterr()
    assert "failed: " in cap.out and "a.png" in cap.out
    assert "[2/3]" in cap.err and "2/3 sessions ok" in cap.err


def test_output_names_are_unique() -> None:
    assert output_names(["a/lab", "b/lab", "c/rec.zip", "lab"]) == ["lab", "lab-2", "rec", "lab-3"]
