"""`run_tuning`: an Optuna study over the params' search space, in-process or on Ray.

The service-level API (the CLI ``python -m pipeline tune`` and the dashboard both call it)::

    from pipeline.tune.study import TuneJob, run_tuning
    result = run_tuning(TuneJob(sessions=("sample_sessions/lab",), out_dir="out/tune", trials=20),
                        progress=print, cancel=threading.Event())
    result.best_params        # Params: the base params with the best trial's values
    result.trials             # [TrialRecord]: every trial of the study (resumed ones too)

How a study runs: the driver (this process) asks Optuna's TPE sampler (seeded) for a trial,
builds its params (`pipeline.tune.space.apply_values`; a combination a model rule refuses is a
failed trial) and sends the sessions to a worker one after the other, in the given order. After
each session it reports the running mean of the objective as the trial's intermediate value;
the median pruner stops a trial whose running mean is below the median of earlier trials at the
same session (after ``prune_startup`` complete trials), so bad trials stop after the first
sessions. With Ray, up to one trial per worker runs at a time. The study lives in
``OUT/study.sqlite3``: calling again with the same OUT continues it (``trials`` more trials,
numbered on from the last), and refuses a different job (other sessions, objective, base
params or search space). A new study's first trial is the base params themselves, so the best
is never worse than the base on the tuning sessions.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

from pydantic import ValidationError

from pipeline.config import Params, describe_validation
from pipeline.tune.executor import Executor, make_executor
from pipeline.tune.objective import ObjectiveConfig, SessionScore, evaluate_session, make_targets
from pipeline.tune.space import SearchDim, apply_values, search_space

STUDY_FILE = "study.sqlite3"
STUDY_NAME = "echotrack"


class CancelFlag(Protocol):
    """Anything with ``is_set()`` (a `threading.Event`)."""

    def is_set(self) -> bool: ...


@dataclass(frozen=True)
class TuneJob:
    """A tuning job. sessions: session paths (scored in this order); out_dir: where the study,
    the best params and the report go; trials: trials to run in this call; base_params: the
    params the trials start from (default: the package defaults); include: search-space
    patterns (`pipeline.tune.space.search_space`; empty = every annotated field); labels:
    one labels file per session for the labels objective (None: next to each session);
    limit: first N frames of each session only; seed: TPE seed; ray: None (in-process),
    ``"local"`` or a cluster address; workers: local Ray CPUs (default all cores);
    prune_startup: complete trials before pruning starts."""

    sessions: tuple[str, ...]
    out_dir: str
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    trials: int = 20
    base_params: Params = field(default_factory=Params)
    include: tuple[str, ...] = ()
    labels: tuple[str, ...] | None = None
    limit: int | None = None
    seed: int = 0
    ray: str | None = None
    workers: int | None = None
    prune_startup: int = 4

    def identity(self) -> dict[str, Any]:
        """What must match for a study to be continued (JSON-able)."""
        base = self.base_params.model_copy(deep=True)
        base.predictor = Params().predictor  # the predictor does not change tracks
        return {
            "sessions": [str(Path(s)) for s in self.sessions],
            "labels": list(self.labels) if self.labels else None,
            "objective": self.objective.as_dict(),
            "limit": self.limit,
            "base_params": base.model_dump(mode="json"),
            "space": [d.as_dict() for d in self.space()],
        }

    def space(self) -> list[SearchDim]:
        return search_space(self.base_params, self.include)


@dataclass(frozen=True)
class TrialRecord:
    """One trial. state: complete, pruned, fail or running; value: the objective (mean over the
    sessions it ran; None for failed); values: the sampled field values by dotted path;
    sessions: per-session scores (`SessionScore` as dicts); feasible: False when it breaks
    the noise constraint; error: why it failed."""

    number: int
    state: str
    value: float | None
    values: dict[str, float]
    sessions: list[dict[str, Any]]
    noise_id_share: float | None
    feasible: bool
    error: str | None = None


@dataclass(frozen=True)
class TrialEvent:
    """Progress after each finished trial: the trial, the best so far, and the counts of this
    call (``done`` of ``budget``) and of the whole study (``study_trials``)."""

    trial: TrialRecord
    best_value: float | None
    best_number: int | None
    done: int
    budget: int
    study_trials: int


@dataclass(frozen=True)
class TuneResult:
    """best_*: the best feasible complete trial (None when no trial completed); best_params:
    the base params with its values (the base params when none completed); trials: every
    trial of the study; files: the written outputs by name; cancelled: stopped by the flag."""

    best_value: float | None
    best_number: int | None
    best_values: dict[str, float]
    best_params: Params
    trials: list[TrialRecord]
    dims: list[SearchDim]
    executor: str
    files: dict[str, str]
    cancelled: bool
    importances: dict[str, float]


def _distributions(dims: list[SearchDim]) -> dict[str, Any]:
    from optuna.distributions import FloatDistribution, IntDistribution

    out: dict[str, Any] = {}
    for d in dims:
        if d.kind == "int":
            out[d.path] = IntDistribution(int(d.low), int(d.high), log=d.log, step=1 if d.log else int(d.step or 1))
        else:
            out[d.path] = FloatDistribution(d.low, d.high, log=d.log, step=None if d.log else d.step)
    return out


def _record(t: Any) -> TrialRecord:
    """A `TrialRecord` from an Optuna FrozenTrial."""
    state = t.state.name.lower()
    cons = t.user_attrs.get("constraint")
    noise = t.user_attrs.get("noise_id_share")
    value: float | None = None
    if state == "complete" and t.value is not None:
        value = float(t.value)
    elif t.intermediate_values:  # pruned or failed: the running mean it had reached
        value = float(t.intermediate_values[max(t.intermediate_values)])
    return TrialRecord(
        number=t.number,
        state=state,
        value=value,
        values={k: float(v) for k, v in t.params.items()},
        sessions=list(t.user_attrs.get("sessions", [])),
        noise_id_share=None if noise is None else float(noise),
        feasible=cons is None or float(cons) <= 0.0,
        error=t.user_attrs.get("error"),
    )


def best_trial(records: list[TrialRecord]) -> TrialRecord | None:
    """The complete trial with the highest value among the feasible ones (among all complete
    ones when none is feasible); ties go to the earlier trial."""
    done = [r for r in records if r.state == "complete" and r.value is not None]
    pool = [r for r in done if r.feasible] or done
    if not pool:
        return None
    return max(pool, key=lambda r: (r.value, -r.number))


def open_study(job: TuneJob, dims: list[SearchDim]) -> Any:
    """Create ``OUT/study.sqlite3`` or load it; refuses a study made by a different job."""
    import optuna

    out = Path(job.out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: not a folder")
    out.mkdir(parents=True, exist_ok=True)
    storage = f"sqlite:///{(out / STUDY_FILE).resolve()}"
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    existing = optuna.create_study(storage=storage, study_name=STUDY_NAME, direction="maximize", load_if_exists=True)
    ident = job.identity()
    stored = existing.user_attrs.get("job")
    if stored is None:
        existing.set_user_attr("job", ident)
    elif stored != ident:
        diff = sorted(k for k in ident if ident[k] != stored.get(k))
        raise ValueError(
            f"{out / STUDY_FILE}: holds a study of another job (different {', '.join(diff)}); "
            "continue it with the same arguments or give a new --out"
        )
    n_before = len(existing.trials)

    def constraints(t: Any) -> tuple[float]:
        return (float(t.user_attrs.get("constraint", 0.0)),)

    sampler = optuna.samplers.TPESampler(
        seed=job.seed + n_before,
        constraints_func=constraints if job.objective.max_noise_share is not None else None,
    )
    pruner = optuna.pruners.MedianPruner(n_startup_trials=job.prune_startup, n_warmup_steps=0)
    study = optuna.load_study(study_name=STUDY_NAME, storage=storage, sampler=sampler, pruner=pruner)
    # trials left running by an interrupted call can never finish
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)
    if n_before == 0:
        start = {d.path: (int(d.default) if d.kind == "int" else d.default) for d in dims if d.low <= d.default <= d.high}
        if start:
            study.enqueue_trial(start, skip_if_exists=True)
    return study


@dataclass
class _Running:
    trial: Any
    params_json: str
    scores: list[SessionScore] = field(default_factory=list)


def run_tuning(
    job: TuneJob,
    progress: Callable[[TrialEvent], None] | None = None,
    cancel: CancelFlag | None = None,
    executor: Executor | None = None,
) -> TuneResult:
    """Run ``job.trials`` more trials of the job's study (module doc) and write its outputs
    (`pipeline.tune.report.write_outputs`: best params file, report, plot).

    progress: called after every finished trial (in this thread). cancel: checked between
    tasks; when set, no new trial starts, running ones are stopped and marked failed, and the
    outputs are written from what finished. executor: overrides the one ``job.ray`` gives
    (closed here only when made here). Raises ValueError on a bad job (missing ground truth or
    labels, unknown search-space pattern, a study of another job in ``out_dir``).
    """
    import optuna
    from optuna.trial import TrialState

    from pipeline.tune.report import write_outputs

    if job.trials < 0:
        raise ValueError(f"trials must be >= 0, got {job.trials}")
    targets = make_targets(list(job.sessions), job.objective.kind, list(job.labels) if job.labels else None)
    dims = job.space()
    if not dims:
        raise ValueError("search space: no tunable field is active in the base params")
    dists = _distributions(dims)
    study = open_study(job, dims)
    own = executor is None
    ex = executor if executor is not None else make_executor(job.ray, job.workers)
    active: dict[Any, _Running] = {}
    asked = done = 0
    cancelled = False
    cfg = job.objective

    def finish(trial: Any, state: TrialState, value: float | None = None, error: str | None = None) -> None:
        nonlocal done
        if error is not None:
            trial.set_user_attr("error", error)
        if state == TrialState.COMPLETE:
            study.tell(trial, value)
        else:
            study.tell(trial, state=state)
        done += 1
        if progress is not None:
            records = [_record(t) for t in study.get_trials(deepcopy=False)]
            rec = next(r for r in records if r.number == trial.number)
            best = best_trial(records)
            progress(TrialEvent(rec, None if best is None else best.value, None if best is None else best.number, done, job.trials, len(records)))

    try:
        while True:
            if cancel is not None and cancel.is_set() and not cancelled:
                cancelled = True
                ex.cancel(list(active))
                for run in active.values():
                    finish(run.trial, TrialState.FAIL, error="cancelled")
                active.clear()
            while not cancelled and asked < job.trials and len(active) < ex.slots:
                trial = study.ask(dists)
                asked += 1
                try:
                    params = apply_values(job.base_params, trial.params)
                except ValidationError as exc:
                    finish(trial, TrialState.FAIL, error=f"invalid params: {describe_validation(exc)}")
                    continue
                run = _Running(trial, params.model_dump_json())
                active[ex.submit(evaluate_session, run.params_json, targets[0], cfg, job.limit)] = run
            if not active:
                break
            handle, outcome = ex.wait_any(list(active))
            run = active.pop(handle)
            if outcome.error is not None:
                finish(run.trial, TrialState.FAIL, error=outcome.error)
                continue
            score: SessionScore = outcome.value
            run.scores.append(score)
            k = len(run.scores)
            mean = sum(s.value for s in run.scores) / k
            noise = sum(s.noise_id_share for s in run.scores) / k
            run.trial.set_user_attr("sessions", [asdict(s) for s in run.scores])
            run.trial.set_user_attr("noise_id_share", noise)
            cons = cfg.constraint(noise)
            if cons is not None:
                run.trial.set_user_attr("constraint", cons)
            if not math.isfinite(mean):
                finish(run.trial, TrialState.FAIL, error=f"objective not finite ({mean})")
                continue
            run.trial.report(mean, step=k - 1)
            if k < len(targets):
                if run.trial.should_prune():
                    finish(run.trial, TrialState.PRUNED)
                    continue
                active[ex.submit(evaluate_session, run.params_json, targets[k], cfg, job.limit)] = run
                continue
            finish(run.trial, TrialState.COMPLETE, mean)
    finally:
        if active:  # an exception in the loop: leave no trial running in the study
            ex.cancel(list(active))
            for run in active.values():
                study.tell(run.trial, state=optuna.trial.TrialState.FAIL)
        if own:
            ex.close()

    records = [_record(t) for t in study.get_trials(deepcopy=False)]
    best = best_trial(records)
    best_params = job.base_params if best is None else apply_values(job.base_params, best.values)
    files, importances = write_outputs(study, job, dims, records, best, best_params)
    return TuneResult(
        best_value=None if best is None else best.value,
        best_number=None if best is None else best.number,
        best_values={} if best is None else dict(best.values),
        best_params=best_params,
        trials=records,
        dims=dims,
        executor=ex.name,
        files=files,
        cancelled=cancelled,
        importances=importances,
    )


def trials_json(records: list[TrialRecord]) -> str:
    """The trial records as a JSON array (for reports and the dashboard)."""
    return json.dumps([asdict(r) for r in records])
