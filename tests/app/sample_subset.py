"""A short subset of a bundled sample session as an upload zip (frames, session.json and the
ground truth of those frames), for app tests that need the real pipeline on real-size scenes."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

SAMPLES = Path(__file__).resolve().parents[2] / "sample_sessions"


def sample_zip(name: str = "crowd", n_frames: int = 60, ground_truth: bool = True) -> bytes:
    """The first ``n_frames`` frames of ``sample_sessions/<name>`` as a zip for an upload."""
    root = SAMPLES / name
    frames = sorted((root / "frames").iterdir())[:n_frames]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for f in frames:
            zf.write(f, f"frames/{f.name}")
        zf.write(root / "session.json", "session.json")
        if ground_truth:
            lines = (root / "ground_truth.csv").read_text(encoding="utf-8").splitlines()
            kept = [ln for ln in lines[1:] if int(ln.split(",")[0]) < n_frames]
            zf.writestr("ground_truth.csv", "\n".join([lines[0], *kept]) + "\n")
    return buf.getvalue()
