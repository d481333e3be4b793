"""``python -m pipeline detect SESSION --out DIR [--params P.json] [--overlays] [--sensor S.json]``.

Writes ``DIR/detections.csv`` (``frame,t,band,x,y,n_points,extent_m,x0,y0,x1,y1``: every red
cluster with band ``red`` and every final candidate detection with band ``blue`` (a live red
cluster that ``detect.liveness.red_detections`` also hands to the tracker is only in the red
rows; the ``track`` command's detections.csv lists it with band ``red``); metres and
seconds) and, with ``--overlays``, one PNG per frame in ``DIR/overlays/`` in the style of the
dissertation's Fig. 6: raw | blur | Otsu | final (red band red, blue band blue, occlusion boxes
yellow, red cluster boxes red, candidate centroids green, detections white).
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from pipeline.config import SensorConfig
from pipeline.detect.params import DetectParams
from pipeline.detect.profiles import load_params_arg
from pipeline.detect.step import Detector
from pipeline.detect.types import DetectionResult
from pipeline.frames import Frame, open_session
from pipeline.outputs import check_output_folder, output_folder, replace_on_success

CSV_COLUMNS: tuple[str, ...] = ("frame", "t", "band", "x", "y", "n_points", "extent_m", "x0", "y0", "x1", "y1")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("detect", help="run the detection front-end over a session")
    p.add_argument("session", help="folder of PNG frames, folder holding frames/, or a zip")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--params", default=None, help="params JSON/YAML (root Params or DetectParams)")
    p.add_argument("--sensor", default=None, help="sensor profile JSON/YAML")
    p.add_argument("--overlays", action="store_true", help="also write Fig. 6 style overlay PNGs")
    p.set_defaults(func=run)
    from pipeline.detect import diagnose

    diagnose.register(sub)


def load_detect_params(path: str | None) -> DetectParams:
    """DetectParams from a file holding either the root `Params` or just the detection part."""
    if path is None:
        return DetectParams()
    return load_params_arg(path).detect


def csv_rows(res: DetectionResult) -> list[list[str]]:
    """The detections.csv rows of one frame: red clusters, then blue detections (a live red
    detection is the red cluster row already)."""
    rows = []
    blue = [d for d in res.detections if d.band == "blue"]
    for band, items in (("red", res.red_clusters), ("blue", blue)):
        for d in items:
            b = d.box_m
            rows.append(
                [
                    str(res.frame_index),
                    f"{res.t:.3f}",
                    band,
                    f"{d.x:.4f}",
                    f"{d.y:.4f}",
                    str(d.n_points),
                    f"{d.extent_m:.4f}",
                    f"{b.x0:.3f}",
                    f"{b.y0:.3f}",
                    f"{b.x1:.3f}",
                    f"{b.y1:.3f}",
                ]
            )
    return rows


def overlay(frame: Frame, res: DetectionResult, sensor: SensorConfig) -> NDArray[np.uint8]:
    """Fig. 6 style panel, BGR uint8 (H + 24, 4 * W + 12, 3): raw | blur | Otsu | final."""
    h, w = frame.image.shape
    gray = [frame.image, res.blurred, np.where(res.otsu_mask, 255, 0).astype(np.uint8)]
    panels = [cv2.cvtColor(g, cv2.COLOR_GRAY2BGR) for g in gray]
    final = np.zeros((h, w, 3), dtype=np.uint8)
    final[res.blue_mask] = (255, 80, 0)
    final[res.red_mask] = (0, 0, 255)
    for b in res.occlusion_boxes:
        cv2.rectangle(final, (b.col0, b.row0), (b.col1, b.row1), (0, 220, 255), 1)
    for c in res.red_clusters:
        b = c.box_px
        cv2.rectangle(final, (b.col0, b.row0), (b.col1, b.row1), (60, 60, 255), 2)
    px = sensor.pixel_size

    def to_px(x: float, y: float) -> tuple[int, int]:
        return (
            int(round((x - sensor.fov_x[0]) / px - 0.5)),
            int(round((y - sensor.fov_y[0]) / px - 0.5)),
        )

    for c in res.candidates:
        cv2.circle(final, to_px(c.x, c.y), 4, (0, 255, 0), -1)
    for d in res.detections:
        cv2.drawMarker(final, to_px(d.x, d.y), (255, 255, 255), cv2.MARKER_CROSS, 14, 2)
    panels.append(final)
    titles = ("raw", "blur", "Otsu", "final" + (" (warm-up)" if res.warming_up else ""))
    gap = np.full((h + 24, 4, 3), 40, dtype=np.uint8)
    cols = []
    for i, (pan, title) in enumerate(zip(panels, titles, strict=True)):
        head = np.zeros((24, w, 3), dtype=np.uint8)
        cv2.putText(head, f"{title}  #{res.frame_index}", (4, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (230, 230, 230), 1)
        cols.append(np.vstack((head, pan)))
        if i < 3:
            cols.append(gap)
    return np.hstack(cols)


def run(args: argparse.Namespace) -> int:
    """The ``detect`` command. Outputs are written only when every frame succeeded: a bad frame
    part-way leaves no detections.csv (an older one is kept as it was) and removes the overlays
    this run wrote."""
    out = check_output_folder(args.out)
    sensor = SensorConfig.load(args.sensor) if args.sensor else None
    src = open_session(args.session, sensor)
    params = load_detect_params(args.params)
    det = Detector(src.sensor, params)
    n_red = n_blue = 0
    written: list[Path] = []
    with output_folder(out) as out, replace_on_success(out / "detections.csv") as tmp_csv:
        over_dir = out / "overlays"
        try:
            if args.overlays:
                over_dir.mkdir(exist_ok=True)
            with tmp_csv.open("w", newline="", encoding="utf-8") as fh:
                writer = csv.writer(fh)
                writer.writerow(CSV_COLUMNS)
                for frame in tqdm(src, total=len(src), desc="detect", unit="frame", file=sys.stderr):
                    res = det.step(frame)
                    rows = csv_rows(res)
                    n_red += len(res.red_clusters)
                    n_blue += len(rows) - len(res.red_clusters)
                    writer.writerows(rows)
                    if args.overlays:
                        path = over_dir / f"{frame.index:06d}.png"
                        if not cv2.imwrite(str(path), overlay(frame, res, src.sensor)):
                            raise OSError(f"{path}: could not write overlay")
                        written.append(path)
        except BaseException:
            for path in written:
                path.unlink(missing_ok=True)
            if args.overlays and over_dir.is_dir() and not any(over_dir.iterdir()):
                over_dir.rmdir()
            raise
    print(
        f"detect: {len(src)} frames, {n_red} red clusters, {n_blue} blue detections -> "
        f"{out / 'detections.csv'}",
        file=sys.stderr,
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run only this command (for tests): ``main(["SESSION", "--out", "DIR"])``."""
    parser = argparse.ArgumentParser(prog="detect")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    args = parser.parse_args(["detect", *(argv or [])])
    return int(args.func(args))
