"""One evaluation of every predictor over every domain: ``python -m pipeline evaluate-prediction``.

Domains (rows of the table; all 1 s horizon, causal, hit = error <= 0.30 m):

- **real-trajectory validation** (`pipeline.predict.realdata.validation_tables`): the UCY
  validation people (split by person and time), 4 Hz windows in the field of view, in five
  conditions: clean, 0.05 / 0.10 / 0.15 m centroid noise per axis, 20 % dropped frames with
  0.10 m noise. Labels: the true position 1 s later.
- **simulated validation**: 30 min of `simulate-trajectories` (seed 2, the dissertation's
  validation set). The simulator's own velocity column is the velocity the walker moves with
  *next* (a look-ahead), so it is dropped: every predictor sees positions only.
- **pipeline tracks of held-out rendered sessions**: labelled track CSVs (`label-tracks`
  output) given with ``--tracks``, or rendered, tracked and labelled into ``--heldout-work``
  (scenes lab, corridor, crowd, stop_and_go, seed 901, 60 s each, `track --params
  pipeline/profiles/tracking_tuned.json --predictor none`). Predictors see the tracker's
  confirmed rows (x, y, vx, vy); labels are the matched ground-truth pedestrian 1 s later.

The default rule (:func:`choose_default`): the lowest mean RMSE over the real-trajectory
conditions among the predictors that are not worse than the tuned ``kalman`` on any row.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.metrics.prediction import euclidean_errors, summarize
from pipeline.predict.api import make_predictor, predict_table, spread_table
from pipeline.predict.dataset import TrackTable, read_tracks_csv, table_from_arrays, targets_of
from pipeline.predict.params import PredictorParams
from pipeline.predict.realdata import UCY_DIR, VAL_CONDITIONS, validation_tables
from pipeline.predict.types import Predictor

PREDICTORS = ("imm", "kalman", "cv", "stay", "lstm", "lstm_dissertation")
HELDOUT_SCENES = ("lab", "corridor", "crowd", "stop_and_go")
HELDOUT_SEED = 901
REAL = "real"  # prefix of the real-trajectory rows


def predictors(names: Sequence[str] = PREDICTORS, params: PredictorParams | None = None) -> dict[str, Predictor]:
    """Fresh predictors of the given kinds with the given (default) settings."""
    p = params or PredictorParams()
    out: dict[str, Predictor] = {}
    for k in names:
        pr = make_predictor(p.model_copy(update={"kind": k}))
        assert pr is not None
        out[k] = pr
    return out


def sim_validation(minutes: float = 30.0, seed: int = 2, velocities: bool = False) -> TrackTable:
    """Simulated trajectories as a table (positions and +1 s labels; the simulator's velocity
    column only with ``velocities``: the dissertation's training data has it)."""
    from pipeline.sim.trajectories import TrajectoryParams, dataset_rows, simulate

    prm = TrajectoryParams.model_validate({})
    rows = dataset_rows(simulate(prm, minutes * 60.0, np.random.default_rng(seed)), prm)
    lab = lambda k: np.array([np.nan if r[k] is None else float(r[k]) for r in rows])  # type: ignore[arg-type]  # noqa: E731
    return table_from_arrays(
        [float(r["t"]) for r in rows],  # type: ignore[arg-type]
        [int(r["id"]) for r in rows],  # type: ignore[arg-type]
        [float(r["x"]) for r in rows],  # type: ignore[arg-type]
        [float(r["y"]) for r in rows],  # type: ignore[arg-type]
        vx=[float(r["vx"]) for r in rows] if velocities else None,  # type: ignore[arg-type]
        vy=[float(r["vy"]) for r in rows] if velocities else None,  # type: ignore[arg-type]
        targets={"x_1s": lab("x_1s"), "y_1s": lab("y_1s")},
    )


def heldout_tracks(work: str | Path, params: str | None = "pipeline/profiles/tracking_tuned.json",
                   seconds: float = 60.0) -> list[Path]:
    """Render, track and label the held-out sessions into ``work`` (kept: re-runs reuse them)."""
    from pipeline.predict.retrain_default import session_dataset

    w = Path(work)
    w.mkdir(parents=True, exist_ok=True)
    log = w / "heldout.log"
    return [session_dataset(w, s, HELDOUT_SEED, seconds, log, params=params) for s in HELDOUT_SCENES]


def score(pred_map: Mapping[str, Predictor], tables: Sequence[TrackTable]) -> dict[str, dict[str, Any]]:
    """Per predictor: summary of the pooled errors over the tables' labelled rows, plus the
    spread's coverage when the predictor has one (share of errors <= 2.45 sigma_m)."""
    out: dict[str, dict[str, Any]] = {}
    for name, pr in pred_map.items():
        errs = []
        inside = []
        t0 = time.perf_counter()
        for tab in tables:
            t1, _ = targets_of(tab, label="auto")
            errs.append(euclidean_errors(predict_table(pr, tab), t1))
            sg = spread_table(pr, tab)
            if sg is not None:
                lab = np.isfinite(t1).all(axis=1)
                inside.append(errs[-1] <= 2.4477 * sg[lab])
        r: dict[str, Any] = dict(summarize(np.concatenate(errs)))
        if inside:
            r["coverage95"] = float(np.mean(np.concatenate(inside)))
        r["seconds"] = round(time.perf_counter() - t0, 2)
        out[name] = r
    return out


def evaluate_all(
    names: Sequence[str] = PREDICTORS,
    *,
    params: PredictorParams | None = None,
    tracks: Sequence[str | Path] = (),
    sim_minutes: float = 30.0,
    ucy_root: str | Path = UCY_DIR,
    seed: int = 1,
) -> dict[str, Any]:
    """{"rows": {domain: {predictor: summary}}, "labelled": {domain: n}, "default": kind}."""
    rows: dict[str, dict[str, Any]] = {}
    labelled: dict[str, int] = {}
    for cond, tab in validation_tables(seed, ucy_root).items():
        rows[f"{REAL}: {cond}"] = score(predictors(names, params), [tab])
    if sim_minutes > 0:
        rows[f"simulated validation ({sim_minutes:g} min)"] = score(predictors(names, params), [sim_validation(sim_minutes)])
    if tracks:
        tabs = [read_tracks_csv(p, confirmed_only=True) for p in tracks]
        rows[f"pipeline tracks, held-out sessions ({len(tabs)})"] = score(predictors(names, params), tabs)
    for k, v in rows.items():
        labelled[k] = int(next(iter(v.values()))["n"])
    return {"rows": rows, "order": list(rows), "labelled": labelled, "default": choose_default(rows),
            "conditions": list(VAL_CONDITIONS)}


def mean_real_rmse(rows: Mapping[str, Mapping[str, Any]], name: str) -> float:
    """Mean RMSE (m) of one predictor over the real-trajectory rows."""
    return float(np.mean([v[name]["rmse_m"] for k, v in rows.items() if k.startswith(REAL)]))


def choose_default(rows: Mapping[str, Mapping[str, Any]], baseline: str = "kalman") -> str | None:
    """The predictor with the lowest mean real-trajectory RMSE among those whose RMSE is not
    above ``baseline``'s on any row (None without the baseline)."""
    names = list(next(iter(rows.values())))
    if baseline not in names:
        return None
    ok = [n for n in names if all(v[n]["rmse_m"] <= v[baseline]["rmse_m"] + 1e-9 for v in rows.values())]
    return min(ok, key=lambda n: mean_real_rmse(rows, n))


def markdown(ev: Mapping[str, Any]) -> str:
    """The table: one row per domain, one column per predictor, cells RMSE m / hit %."""
    rows = {k: ev["rows"][k] for k in ev.get("order", ev["rows"])}
    names = [n for n in PREDICTORS if n in next(iter(rows.values()))]
    names += [n for n in next(iter(rows.values())) if n not in names]
    head = "| data (labelled rows) | " + " | ".join(f"`{n}`" for n in names) + " |"
    lines = [head, "|---|" + "---|" * len(names)]
    for k, v in rows.items():
        cells = [f"{v[n]['rmse_m']:.3f} / {100 * v[n]['hit_rate']:.1f} %" for n in names]
        lines.append(f"| {k} ({ev['labelled'][k]}) | " + " | ".join(cells) + " |")
    lines.append(
        "| **mean RMSE of the real-trajectory rows** | "
        + " | ".join(f"**{mean_real_rmse(rows, n):.3f}**" for n in names) + " |"
    )
    return "\n".join(lines)


def plot(ev: Mapping[str, Any], path: str | Path) -> None:
    """PNG of RMSE and hit rate per real-trajectory condition, one line per predictor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = {k: ev["rows"][k] for k in ev.get("order", ev["rows"]) if k.startswith(REAL)}
    names = [n for n in PREDICTORS if n in next(iter(rows.values()))]
    labels = [k[len(REAL) + 2 :].replace(", noise", ",\nnoise") for k in rows]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for n in names:
        style = {"lw": 2.5} if n == ev.get("default") else {"lw": 1.2}
        axes[0].plot(labels, [rows[k][n]["rmse_m"] for k in rows], marker="o", label=n, **style)
        axes[1].plot(labels, [100 * rows[k][n]["hit_rate"] for k in rows], marker="o", label=n, **style)
    axes[0].set_ylabel("RMSE at +1 s (m)")
    axes[1].set_ylabel("hit rate, error <= 0.30 m (%)")
    for a in axes:
        a.grid(alpha=0.3)
        a.tick_params(axis="x", labelsize=8)
    axes[0].legend(fontsize=8)
    fig.suptitle("Real-trajectory validation (UCY validation people, 4 Hz, field of view)")
    fig.tight_layout()
    fig.savefig(str(path), dpi=90)
    plt.close(fig)
