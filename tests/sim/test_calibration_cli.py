"""``python -m pipeline.sim.calibration`` names a bad folder or frame instead of failing inside."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.sim.calibration import main


def test_missing_empty_and_wrong_size_folders(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--real", str(tmp_path / "nope")]) == 2
    assert f"{tmp_path / 'nope'}: no such directory" in capsys.readouterr().err
    assert main(["--real", str(tmp_path)]) == 2
    assert f"{tmp_path}: no .png files" in capsys.readouterr().err
    assert cv2.imwrite(str(tmp_path / "small.png"), np.zeros((200, 300), np.uint8))
    assert main(["--real", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "small.png: image is 300 x 200 px, expected 600 x 350 px" in err
