"""What a tuning call writes to its OUT folder (besides ``study.sqlite3``).

- ``best_params.json``: the root params of the best trial (loadable by ``track --params``,
  ``batch --params`` and the dashboard's presets); the base params' predictor is kept.
- ``trials.csv``: one row per trial (number, state, value, noise_id_share, feasible, values).
- ``report.json`` / ``report.md``: the job, trial counts by state, the best trials with their
  per-session scores, the search space and the parameter importances (Optuna's fANOVA over
  the complete trials; empty with fewer than two).
- ``objective.png``: objective vs trial number (complete, pruned at their last running mean,
  best so far).
"""

from __future__ import annotations

import csv
import json
from collections import Counter
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pipeline.config import Params

if TYPE_CHECKING:
    from pipeline.tune.space import SearchDim
    from pipeline.tune.study import TrialRecord, TuneJob


def importances(study: Any) -> dict[str, float]:
    """fANOVA importances of the parameters over the complete trials ({} when they cannot be
    computed: fewer than two complete trials, or no variation)."""
    import optuna
    from optuna.trial import TrialState

    complete = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    if len(complete) < 2 or len({t.value for t in complete}) < 2:
        return {}
    try:
        imp = optuna.importance.get_param_importances(
            study, evaluator=optuna.importance.FanovaImportanceEvaluator(seed=0)
        )
    except (RuntimeError, ValueError, ZeroDivisionError):
        return {}
    return {k: round(float(v), 4) for k, v in imp.items()}


def plot_objective(records: list[TrialRecord], path: Path, title: str) -> None:
    """Objective vs trial number as a PNG (matplotlib, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    comp = [(r.number, r.value) for r in records if r.state == "complete" and r.value is not None]
    pruned = [(r.number, r.value) for r in records if r.state == "pruned" and r.value is not None]
    ax.scatter([n for n, _ in comp], [v for _, v in comp], s=18, c="tab:blue", label="complete")
    if pruned:
        ax.scatter([n for n, _ in pruned], [v for _, v in pruned], s=18, marker="x", c="tab:gray", label="pruned (running mean)")
    best_x: list[int] = []
    best_y: list[float] = []
    best: float | None = None
    for r in sorted(records, key=lambda r: r.number):
        if r.state != "complete" or r.value is None:
            continue
        if r.feasible and (best is None or r.value > best):
            best = r.value
        if best is not None:
            best_x.append(r.number)
            best_y.append(best)
    if best_x:
        ax.step(best_x, best_y, where="post", c="tab:red", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_outputs(
    study: Any,
    job: TuneJob,
    dims: list[SearchDim],
    records: list[TrialRecord],
    best: TrialRecord | None,
    best_params: Params,
) -> tuple[dict[str, str], dict[str, float]]:
    """Write the files of the module doc into ``job.out_dir``; returns ({name: path}, importances)."""
    out = Path(job.out_dir)
    files: dict[str, str] = {}
    p = out / "best_params.json"
    p.write_text(best_params.model_dump_json(indent=2) + "\n", encoding="utf-8")
    files["best_params"] = str(p)

    paths = [d.path for d in dims]
    p = out / "trials.csv"
    with p.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["number", "state", "value", "noise_id_share", "feasible", *paths])
        for r in records:
            w.writerow([
                r.number, r.state, "" if r.value is None else f"{r.value:.5f}",
                "" if r.noise_id_share is None else f"{r.noise_id_share:.4f}", int(r.feasible),
                *[("" if k not in r.values else f"{r.values[k]:.6g}") for k in paths],
            ])
    files["trials"] = str(p)

    imp = importances(study)
    counts = Counter(r.state for r in records)
    ranked = sorted(
        (r for r in records if r.state == "complete" and r.value is not None),
        key=lambda r: (not r.feasible, -(r.value or 0.0), r.number),
    )
    ident = job.identity()
    report: dict[str, Any] = {
        "objective": ident["objective"],
        "sessions": ident["sessions"],
        "limit": job.limit,
        "trials": dict(counts),
        "best": None if best is None else asdict(best),
        "top": [asdict(r) for r in ranked[:5]],
        "importances": imp,
        "space": [d.as_dict() for d in dims],
        "best_params_file": files["best_params"],
    }
    p = out / "report.json"
    p.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    files["report_json"] = str(p)

    obj = job.objective
    how = (
        f"{obj.metric} - {obj.noise_penalty:g} x noise-ID share"
        if obj.max_noise_share is None
        else f"{obj.metric}, noise-ID share <= {obj.max_noise_share:g}"
    )
    lines = [
        f"# Tuning report ({obj.kind} objective: {how})",
        "",
        f"Sessions: {', '.join(ident['sessions'])}" + (f" (first {job.limit} frames)" if job.limit else ""),
        f"Trials: {len(records)} ({', '.join(f'{n} {s}' for s, n in sorted(counts.items()))})",
        "",
        "## Best trials",
        "",
        "| trial | value | noise-ID share | feasible | per session |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in ranked[:5]:
        per = ", ".join(f"{s['session']} {s['value']:.3f}" for s in r.sessions)
        noise = "" if r.noise_id_share is None else f"{r.noise_id_share:.3f}"
        lines.append(f"| {r.number} | {r.value:.4f} | {noise} | {'yes' if r.feasible else 'no'} | {per} |")
    lines += ["", "## Best values (base -> best)", "", "| parameter | base | best | range | importance |", "| --- | --- | --- | --- | --- |"]
    for d in dims:
        b = "" if best is None or d.path not in best.values else f"{best.values[d.path]:.4g}"
        rng = f"{d.low:g}..{d.high:g}{' log' if d.log else ''}"
        lines.append(f"| {d.path} | {d.default:.4g} | {b} | {rng} | {imp.get(d.path, '')} |")
    lines += ["", f"Best params file: `{files['best_params']}`; plot: `objective.png`.", ""]
    p = out / "report.md"
    p.write_text("\n".join(lines), encoding="utf-8")
    files["report_md"] = str(p)

    p = out / "objective.png"
    plot_objective(records, p, f"{obj.kind} objective ({how}), {len(records)} trials")
    files["plot"] = str(p)
    return files, imp
