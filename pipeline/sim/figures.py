"""Figures of docs/simulator.md: ``python -m pipeline.sim.figures --out docs/simulator``.

Writes ``sim_lab_frames.png`` (four frames of the lab sample session), ``sim_labels.png`` (a frame
and its per-pixel label mask), ``sim_psf.png`` (single point reflectors on and off axis) and
``sim_trajectories.png`` (first 5 minutes of the trajectory simulator, cf. dissertation Fig. 7).
Drawing uses OpenCV only.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from pipeline.config import SensorConfig
from pipeline.geometry import m_to_px
from pipeline.sim.physics import PhysicsParams
from pipeline.sim.scenes import Reflector, Scene
from pipeline.sim.session import SceneSimulator
from pipeline.sim.trajectories import TrajectoryParams, simulate

REPO = Path(__file__).resolve().parents[2]
PALETTE = {1: (90, 90, 90), 2: (255, 255, 255), 3: (0, 0, 255), 4: (255, 0, 255)}
PED_COLOURS = [(0, 255, 0), (255, 160, 0), (0, 220, 255), (255, 0, 160), (160, 255, 160), (0, 128, 255), (200, 200, 0), (128, 0, 255)]


def _sep(w: int) -> NDArray[np.uint8]:
    return np.full((4, w), 128, np.uint8)


def lab_frames(session: Path) -> NDArray[np.uint8]:
    names = sorted((session / "frames").glob("*.png"))
    ims = [np.asarray(cv2.imread(str(names[i]), cv2.IMREAD_GRAYSCALE), np.uint8) for i in (40, 160, 280, 400)]
    vs = np.full((350, 4), 128, np.uint8)
    top = np.hstack([ims[0], vs, ims[1]])
    bot = np.hstack([ims[2], vs, ims[3]])
    return np.asarray(np.vstack([top, _sep(top.shape[1]), bot]), np.uint8)


def label_figure(scene_name: str = "lab", seed: int = 1) -> NDArray[np.uint8]:
    from pipeline.sim.scenes import load_scene

    sensor = SensorConfig.model_validate({})
    sim = SceneSimulator(load_scene(scene_name), sensor, 60.0, np.random.default_rng(seed))
    fr = sim.render(0, 30.0)
    col = np.zeros(fr.labels.shape + (3,), np.uint8)
    for k, c in PALETTE.items():
        col[fr.labels == k] = c
    for k in range(1, 20):
        col[fr.labels == 10 + k] = PED_COLOURS[(k - 1) % len(PED_COLOURS)]
    for g in fr.truth:
        rr, cc = m_to_px(g.x, g.y, sensor)
        cv2.drawMarker(col, (int(round(float(cc))), int(round(float(rr)))), PED_COLOURS[(g.id - 1) % len(PED_COLOURS)], cv2.MARKER_CROSS, 14, 2)
    img = cv2.cvtColor(fr.image, cv2.COLOR_GRAY2BGR)
    return np.asarray(np.hstack([img, np.full((350, 4, 3), 128, np.uint8), col]), np.uint8)


def psf_figure() -> NDArray[np.uint8]:
    sensor = SensorConfig.model_validate({})
    scene = Scene(
        name="psf",
        reflectors=[
            Reflector(at=(0.0, 2.5), strength=1.0, shape="point", height=0.595),
            Reflector(at=(-2.3, 1.4), strength=1.6, shape="point", height=0.595),
            Reflector(at=(1.2, 3.2), strength=1.2, shape="point", height=0.595),
        ],
        physics=PhysicsParams(splash_level=0.0),
    )
    sim = SceneSimulator(scene, sensor, 1.0, np.random.default_rng(0))
    return sim.render(0, 0.0).image


def trajectory_figure(minutes: float = 5.0, seed: int = 1) -> NDArray[np.uint8]:
    prm = TrajectoryParams.model_validate({})
    sensor = SensorConfig.model_validate({})
    trajs = simulate(prm, minutes * 60.0, np.random.default_rng(seed))
    img = np.full((sensor.height, sensor.width, 3), 255, np.uint8)
    rng = np.random.default_rng(0)
    for tr in trajs:
        colour = tuple(int(v) for v in rng.integers(0, 200, 3))
        rows, cols = m_to_px(tr.xy[:, 0], tr.xy[:, 1], sensor)
        for i in range(len(tr.xy) - 1):
            sp = float(np.hypot(*tr.v[i]))
            p0 = (int(round(float(cols[i]))), int(round(float(rows[i]))))
            p1 = (int(round(float(cols[i + 1]))), int(round(float(rows[i + 1]))))
            if tr.paused[i]:
                cv2.circle(img, p0, 4, colour, -1)
            else:
                cv2.line(img, p0, p1, colour, 1 + int(round((sp - 0.5) / 1.5 * 4)))
    return img


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.sim.figures", description=__doc__)
    ap.add_argument("--out", default=str(REPO / "docs" / "simulator"))
    ap.add_argument("--session", default=str(REPO / "sample_sessions" / "lab"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out / "sim_lab_frames.png"), lab_frames(Path(args.session)))
    cv2.imwrite(str(out / "sim_labels.png"), label_figure())
    cv2.imwrite(str(out / "sim_psf.png"), psf_figure())
    cv2.imwrite(str(out / "sim_trajectories.png"), trajectory_figure())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
