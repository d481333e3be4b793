"""Fixtures of the tuning tests: small sessions whose ground truth is known."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pipeline.config import Params
from pipeline.detect.profiles import load_profile
from pipeline.runner import run_session

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "sample_sessions"
FRAMES = 40  # 10 s of a sample session


def true_params() -> Params:
    """The params whose own output is the test sessions' ground truth."""
    p = load_profile("tracking_tuned")
    p.predictor.kind = "none"
    return p


def make_self_truth(sample: str, out: Path, params: Params, frames: int = FRAMES) -> Path:
    """A session made of a sample session's first ``frames`` frames whose ground_truth.csv is
    the pipeline's own tracks with ``params``: those params score exactly 1 on it (HOTA and
    IDF1, no noise IDs), any params whose tracks differ score less."""
    src = SAMPLES / sample
    out.mkdir(parents=True)
    (out / "frames").mkdir()
    for f in sorted((src / "frames").glob("*.png"))[:frames]:
        (out / "frames" / f.name).symlink_to(f)
    shutil.copy(src / "session.json", out / "session.json")
    run = run_session(out, params)
    lines = ["frame,t,id,x,y,vx,vy,visible"]
    lines += [f"{r['frame']},{r['t']},{r['id']},{r['x']},{r['y']},{r['vx']},{r['vy']},1" for r in run.tracks]
    (out / "ground_truth.csv").write_text("\n".join(lines) + "\n")
    assert len(run.track_ids) >= 2, f"{sample}: too few tracks for a known-answer session"
    return out


@pytest.fixture(scope="module")
def truth_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_self_truth("crowd", tmp_path_factory.mktemp("truth") / "crowd10", true_params())
