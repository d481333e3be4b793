"""Tiny synthetic tracks for the prediction tests (no simulator needed)."""

from __future__ import annotations

import numpy as np

from pipeline.predict.dataset import TrackTable, table_from_arrays


def straight(
    n: int = 40, x0: float = -2.0, y0: float = 1.0, vx: float = 1.0, vy: float = 0.3,
    dt: float = 0.25, t0: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, x, y) of a constant-velocity walk sampled every dt seconds."""
    t = t0 + dt * np.arange(n)
    return t, x0 + vx * (t - t0), y0 + vy * (t - t0)


def curved_table(
    rng: np.random.Generator, n_tracks: int = 12, n: int = 48, noise: float = 0.0,
    x_offset: float = 0.0,
) -> TrackTable:
    """Tracks on circular arcs of random speed / turn rate, optional centroid noise (m)."""
    ts, ids, xs, ys = [], [], [], []
    for k in range(n_tracks):
        speed = rng.uniform(0.6, 1.8)
        head = rng.uniform(-np.pi, np.pi)
        turn = rng.uniform(-0.4, 0.4)
        t = 0.25 * np.arange(n)
        h = head + turn * t
        dx = np.cumsum(speed * np.cos(h) * 0.25)
        dy = np.cumsum(speed * np.sin(h) * 0.25)
        ts.append(t)
        ids.append(np.full(n, k))
        xs.append(x_offset + rng.uniform(-1, 1) + dx + rng.normal(0, noise, n) * (noise > 0))
        ys.append(1.8 + rng.uniform(-0.5, 0.5) + dy + rng.normal(0, noise, n) * (noise > 0))
    return table_from_arrays(
        np.concatenate(ts), np.concatenate(ids), np.concatenate(xs), np.concatenate(ys)
    )


def write_csv(path: str, table: TrackTable, with_targets: bool = False) -> None:
    """Write a table as t,id,x,y (+ self-derived x_1s,y_1s when with_targets)."""
    from pipeline.predict.dataset import self_targets

    header = ["t", "id", "x", "y"] + (["x_1s", "y_1s"] if with_targets else [])
    tg = self_targets(table, 1.0) if with_targets else None
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(",".join(header) + "\n")
        for k in range(len(table)):
            cells = [f"{table.t[k]:.4f}", table.ids[k], f"{table.x[k]:.5f}", f"{table.y[k]:.5f}"]
            if tg is not None:
                cells += ["" if np.isnan(v) else f"{v:.5f}" for v in tg[k]]
            fh.write(",".join(cells) + "\n")
