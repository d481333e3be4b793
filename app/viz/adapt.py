"""Adapters: pipeline `FrameResult`s and stored per-frame results -> `FrameView` / `LayerImages`.

The dashboard draws from `FrameView` (vector layers) and `LayerImages` (bit masks); these
functions are the only place that knows the pipeline's and the backend's result shapes.
Image layers are kept compactly per frame as one zlib-compressed uint8 "layer code" image
(bit 0 Otsu, bit 1 red band, bit 2 blue band, bit 3 foreground).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from app.viz.draw import FrameView, LayerImages, TrackView, pixel_box_to_m
from pipeline.config import SensorConfig
from pipeline.types import FrameResult

BIT_OTSU = 1
BIT_RED = 2
BIT_BLUE = 4
BIT_FOREGROUND = 8
CODE_MAGIC = b"ETZ1"


def view_from_result(res: FrameResult, sensor: SensorConfig, gt: NDArray[np.float64] | None = None) -> FrameView:
    """A pipeline `FrameResult` -> `FrameView` (metres; boxes as [x0, y0, x1, y1])."""
    det = res.detection
    dets = np.asarray([[d.x, d.y] for d in det.detections], np.float64).reshape(-1, 2)
    red_det = np.asarray([d.band == "red" for d in det.detections], dtype=bool)
    red = np.asarray(
        [[c.box_m.x0, c.box_m.y0, c.box_m.x1, c.box_m.y1] for c in det.red_clusters], np.float64
    ).reshape(-1, 4)
    occ = np.asarray(
        [pixel_box_to_m(b.col0, b.row0, b.col1, b.row1, sensor) for b in det.occlusion_boxes],
        np.float64,
    ).reshape(-1, 4)
    cand = np.asarray(
        [[c.box_m.x0, c.box_m.y0, c.box_m.x1, c.box_m.y1] for c in det.candidates], np.float64
    ).reshape(-1, 4)
    tracks = tuple(
        TrackView(id=tr.id, x=tr.x, y=tr.y, vx=tr.vx, vy=tr.vy, status=tr.status) for tr in res.tracks
    )
    preds = {k: (p.x, p.y) for k, p in res.predictions.items()}
    # the forecast's spread, when the predictor gives one (Prediction.sigma_m)
    sigma = {k: float(s) for k, p in res.predictions.items() if (s := getattr(p, "sigma_m", None)) is not None}
    return FrameView(
        index=res.index,
        t=res.t,
        detections=dets,
        tracks=tracks,
        predictions=preds,
        prediction_sigma=sigma,
        red_boxes=red,
        occlusion_boxes=occ,
        candidate_boxes=cand,
        gt=gt if gt is not None else np.zeros((0, 3)),
        red_detection=red_det,
    )


def layers_from_result(res: FrameResult) -> LayerImages:
    det = res.detection
    return LayerImages(otsu_mask=det.otsu_mask, red_mask=det.red_mask, blue_mask=det.blue_mask)


def layer_code(res: FrameResult) -> NDArray[np.uint8]:
    """The frame's image layers as one (H, W) uint8 array of bit codes (see module doc)."""
    det = res.detection
    return (
        det.otsu_mask.astype(np.uint8) * BIT_OTSU
        | det.red_mask.astype(np.uint8) * BIT_RED
        | det.blue_mask.astype(np.uint8) * BIT_BLUE
        | det.foreground.astype(np.uint8) * BIT_FOREGROUND
    )


def encode_code(code: NDArray[np.uint8]) -> bytes:
    """A layer-code array, compressed: ``ETZ1``, height and width (uint32 LE), zlib level 1 of
    the bytes (a few kB per frame; ~5x faster to make than a PNG, and smaller)."""
    c = np.ascontiguousarray(code, dtype=np.uint8)
    if c.ndim != 2:
        raise ValueError(f"layer code must be 2-D, got shape {c.shape}")
    return CODE_MAGIC + struct.pack("<II", *c.shape) + zlib.compress(c.tobytes(), 1)


def encode_layers(res: FrameResult) -> bytes:
    """The frame's image layers as one small compressed bit-code image (see module doc)."""
    return encode_code(layer_code(res))


def decode_layers(data: bytes) -> LayerImages:
    code = decode_code(data)
    return LayerImages(
        otsu_mask=(code & BIT_OTSU) > 0,
        red_mask=(code & BIT_RED) > 0,
        blue_mask=(code & BIT_BLUE) > 0,
    )


def decode_code(data: bytes) -> NDArray[np.uint8]:
    """The (H, W) uint8 layer code of `encode_code` (or of a PNG of one)."""
    if data[:4] == CODE_MAGIC:
        h, w = struct.unpack("<II", data[4:12])
        try:
            raw = zlib.decompress(data[12:])
        except zlib.error as exc:
            raise ValueError(f"could not decode layer image: {exc}") from exc
        if len(raw) != h * w:
            raise ValueError("could not decode layer image: wrong size")
        return np.frombuffer(raw, np.uint8).reshape(h, w)
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError("could not decode layer image")
    return np.asarray(img, np.uint8)


def _boxes(items: Any, keys: tuple[str, str, str, str] = ("x0", "y0", "x1", "y1")) -> NDArray[np.float64]:
    rows: list[list[float]] = []
    for it in items or ():
        if isinstance(it, Mapping):
            src = it.get("box_m", it)
            if isinstance(src, Mapping) and all(k in src for k in keys):
                rows.append([float(src[k]) for k in keys])
            elif isinstance(src, list | tuple) and len(src) == 4:
                rows.append([float(v) for v in src])
        elif isinstance(it, list | tuple) and len(it) == 4:
            rows.append([float(v) for v in it])
    return np.asarray(rows, np.float64).reshape(-1, 4)


def view_from_json(
    data: Mapping[str, Any], sensor: SensorConfig, gt: NDArray[np.float64] | None = None
) -> FrameView:
    """A stored per-frame result (JSON dict from the backend) -> `FrameView`.

    Accepts the backend's shape (index/t, detections [{x, y, ...}], tracks [{id, x, y, vx, vy,
    status}], predictions {id: {x, y}} or [{track_id, x, y}], red_clusters/occlusion_boxes/
    candidates as boxes in metres or pixel boxes {col0,row0,col1,row1}).
    """
    dets = np.asarray(
        [[float(d["x"]), float(d["y"])] for d in data.get("detections", ()) or ()], np.float64
    ).reshape(-1, 2)
    red_det = np.asarray(
        [d.get("band") == "red" for d in data.get("detections", ()) or ()], dtype=bool
    )
    tracks = tuple(
        TrackView(
            id=int(tr["id"]),
            x=float(tr["x"]),
            y=float(tr["y"]),
            vx=float(tr.get("vx", 0.0) or 0.0),
            vy=float(tr.get("vy", 0.0) or 0.0),
            status=str(tr.get("status", "confirmed")),
        )
        for tr in data.get("tracks", ()) or ()
    )
    preds: dict[int, tuple[float, float]] = {}
    sigma: dict[int, float] = {}
    raw_preds = data.get("predictions", {}) or {}
    items = raw_preds.items() if isinstance(raw_preds, Mapping) else ((p.get("track_id", p.get("id")), p) for p in raw_preds)
    for k, p in items:
        preds[int(k)] = (float(p["x"]), float(p["y"]))
        if p.get("sigma_m") is not None:  # the forecast's spread (m), when the predictor gives one
            sigma[int(k)] = float(p["sigma_m"])
    for tr in data.get("tracks", ()) or ():
        if "x_pred_1s" in tr and tr["x_pred_1s"] is not None and int(tr["id"]) not in preds:
            preds[int(tr["id"])] = (float(tr["x_pred_1s"]), float(tr["y_pred_1s"]))
    occ_items = data.get("occlusion_boxes", ()) or ()
    occ_rows: list[tuple[float, float, float, float]] = []
    metre_occ: list[Any] = []
    for b in occ_items:
        if isinstance(b, Mapping) and "col0" in b:
            occ_rows.append(
                pixel_box_to_m(int(b["col0"]), int(b["row0"]), int(b["col1"]), int(b["row1"]), sensor)
            )
        else:
            metre_occ.append(b)
    occ = np.concatenate(
        [np.asarray(occ_rows, np.float64).reshape(-1, 4), _boxes(metre_occ)], axis=0
    )
    return FrameView(
        index=int(data.get("index", data.get("frame", 0))),
        t=float(data.get("t", 0.0)),
        detections=dets,
        tracks=tracks,
        predictions=preds,
        prediction_sigma=sigma,
        red_boxes=_boxes(data.get("red_clusters", ())),
        occlusion_boxes=occ,
        candidate_boxes=_boxes(data.get("candidates", ())),
        gt=gt if gt is not None else np.zeros((0, 3)),
        red_detection=red_det,
    )
