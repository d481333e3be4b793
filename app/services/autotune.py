"""Auto-tune: an Optuna study (`pipeline.tune.study.run_tuning`, in-process) over a session's
frames as a background job, scored against its ground truth (objective ``gt``) or its labels
(``labels``), with progress (trials done, best so far, the history for a plot), cancel, and
*apply best* (save the best params as a preset and re-run the session with it).

Where things live: the job's row in ``autotune_jobs`` (status, progress, best params, trial
history as JSON); its folder ``<data_dir>/autotune/<job id>/``: ``session/`` (the session's
frames hard-linked as ``frames/<index>.png`` so frame i is at i x frame_interval, its
``session.json``, and ``ground_truth.csv`` or ``labels.csv``) and ``study/`` (the Optuna
study ``study.sqlite3``, best params file, report and plot written by the tuner).

Labels input: the session's labelled run with the most labelled tracks (ties: the newest) is
written as ``labels.csv`` (``t,id,x,y,label``: every track row of that run, its user label or
empty; t = frame index x frame_interval, the times the tuner's runs see), so labels made on one
run keep counting after the params and the track IDs change (docs/tuning.md, labels objective).

Job keys: `app.jobs.JobManager` keys jobs by run id; an auto-tune job uses ``-<job id>``.
"""

from __future__ import annotations

import csv
import json
import logging
import os
import shutil
import time
from pathlib import Path
from typing import Any

from app.jobs import USER_PRIORITY, Job
from app.schemas import AutotuneApplied, AutotuneOptions, AutotuneOut, TrialOut
from app.services.errors import BadInput, Conflict
from app.services.labels import LabelsMixin
from app.services.presets import PresetsMixin
from app.services.runs import RunsMixin
from pipeline.config import Params

log = logging.getLogger("app.services")

OBJECTIVES = ("gt", "labels")
METRICS = ("hota", "idf1")


def _key(tid: int) -> int:
    return -int(tid)


class AutotuneMixin(RunsMixin, LabelsMixin, PresetsMixin):
    """Auto-tune jobs of a session."""

    def _autotune_dir(self, tid: int) -> Path:
        return self.settings.data_dir / "autotune" / str(int(tid))

    def autotune_options(self, sid: int) -> AutotuneOptions:
        """What auto-tune can use on session ``sid``: its ground truth, its labelled runs (run
        id -> labelled tracks) and the objective picked when none is given (gt first)."""
        self.store.session_row(sid)
        stats = self.store.session_stats(sid)
        labelled = self._scorable_labelled_runs(sid)
        default = "gt" if stats["has_ground_truth"] else ("labels" if labelled else None)
        return AutotuneOptions(
            session_id=sid, has_ground_truth=stats["has_ground_truth"], labelled_runs=labelled,
            default_objective=default,  # type: ignore[arg-type]
        )

    def _scorable_labelled_runs(self, sid: int) -> dict[int, int]:
        """Labelled runs with at least one pedestrian or noise label -> labelled tracks."""
        out = {}
        for rid, n in self.store.labelled_track_counts(sid).items():
            if any(lab in ("pedestrian", "noise") for lab in self._labels_map(rid).values()):
                out[rid] = n
        return out

    def start_autotune(
        self,
        sid: int,
        objective: str | None = None,
        trials: int = 20,
        metric: str = "hota",
        preset: str | None = None,
        limit: int | None = None,
        seed: int = 0,
    ) -> AutotuneOut:
        """Queue an auto-tune job of session ``sid``: ``trials`` Optuna trials (TPE, seeded by
        ``seed``) of the pipeline on its frames (the first ``limit`` only when given), each
        scored by ``metric`` (hota / idf1) minus 0.5 x its noise-ID share against the
        ground truth (``objective='gt'``) or the labels (``'labels'``; None picks gt when the
        session has ground truth, else labels), starting from ``preset``'s params (default:
        the package defaults). Progress: `get_autotune` and ``autotune_progress`` events (one
        per finished trial), then ``autotune_done``. Raises `NotFound` (session, preset),
        `BadInput` naming the field (objective not available on this session, trials < 1,
        unknown metric, a session without frames)."""
        opts = self.autotune_options(sid)
        if objective is None:
            if opts.default_objective is None:
                raise BadInput(
                    f"objective: session {sid} has no ground truth and no run with pedestrian or noise "
                    "labels; label some tracks first"
                )
            objective = opts.default_objective
        if objective not in OBJECTIVES:
            raise BadInput(f"objective {objective!r}: expected one of {', '.join(OBJECTIVES)}")
        if objective == "gt" and not opts.has_ground_truth:
            raise BadInput(f"objective 'gt': session {sid} has no ground truth (use objective 'labels')")
        if objective == "labels" and not opts.labelled_runs:
            raise BadInput(
                f"objective 'labels': session {sid} has no run with tracks labelled pedestrian or noise"
            )
        if metric not in METRICS:
            raise BadInput(f"metric {metric!r}: expected one of {', '.join(METRICS)}")
        if not isinstance(trials, int) or trials < 1:
            raise BadInput(f"trials: must be an integer >= 1, got {trials!r}")
        if limit is not None and limit < 1:
            raise BadInput(f"limit: must be >= 1 frame, got {limit}")
        n_frames = self.store.frame_count(sid)
        if n_frames == 0:
            raise BadInput(f"session {sid} has no frames to tune on")
        base = Params.model_validate_json(self.store.preset_row(preset)["params"]) if preset else Params()
        config = {"seed": int(seed), "limit": limit, "base_params": base.model_dump(mode="json")}
        tid = self.store.create_autotune(sid, objective, metric, trials, preset, json.dumps(config))
        out = self.get_autotune(tid)
        self.bus.emit("autotune_created", session_id=sid, autotune=out.model_dump(mode="json"))
        self.jobs.submit(_key(tid), lambda job: self._autotune_job(job, tid), USER_PRIORITY)
        return out

    def get_autotune(self, tid: int) -> AutotuneOut:
        """Auto-tune job ``tid``: status, trials done of the budget, best so far and the trial
        history (each trial's value and the best so far, for a plot)."""
        r = self.store.autotune_row(tid)
        return AutotuneOut(
            id=int(r["id"]), session_id=int(r["session_id"]), objective=r["objective"], metric=r["metric"],
            status=r["status"], budget=int(r["budget"]), trials_done=int(r["trials_done"]),
            best_value=r["best_value"], best_number=r["best_number"],
            best_values=json.loads(r["best_values"] or "{}"),
            history=[TrialOut.model_validate(h) for h in json.loads(r["history"] or "[]")],
            error=r["error"], preset=r["preset"], applied_preset=r["applied_preset"],
            applied_run_id=r["applied_run_id"], created_at=float(r["created_at"]), finished_at=r["finished_at"],
        )

    def list_autotunes(self, sid: int) -> list[AutotuneOut]:
        """The auto-tune jobs of session ``sid``, oldest first."""
        self.store.session_row(sid)
        return [self.get_autotune(int(r["id"])) for r in self.store.autotune_rows(sid)]

    def cancel_autotune(self, tid: int) -> AutotuneOut:
        """Ask a queued / running auto-tune job to stop: no new trial starts, the running one
        is stopped, the best of the finished trials stays available (status ``cancelled``).
        A finished job is returned unchanged."""
        self.store.autotune_row(tid)
        self.jobs.cancel(_key(tid))
        return self.get_autotune(tid)

    def wait_autotune(self, tid: int, timeout: float | None = 600.0) -> AutotuneOut:
        """Block until auto-tune job ``tid`` is no longer queued / running (scripts, tests)."""
        self.store.autotune_row(tid)
        self.jobs.wait(_key(tid), timeout=timeout)
        return self.get_autotune(tid)

    def apply_autotune(self, tid: int, preset: str | None = None) -> AutotuneApplied:
        """Save the best params of a finished (done or cancelled) auto-tune job as preset
        ``preset`` (default ``autotune-<tid>``; an existing preset of that name is replaced)
        and start a re-run of its session with it (named after the preset). Raises `Conflict`
        while the job runs or when it has no complete trial."""
        r = self.store.autotune_row(tid)
        if r["status"] in ("queued", "running"):
            raise Conflict(f"auto-tune job {tid} is still {r['status']}; wait for it or cancel it first")
        if r["best_params"] is None:
            raise Conflict(f"auto-tune job {tid} has no complete trial to apply ({r['status']})")
        name = preset or f"autotune-{tid}"
        saved = self.put_preset(name, Params.model_validate_json(r["best_params"]))
        run = self.create_run(int(r["session_id"]), preset=name)
        self.store.update_autotune(tid, applied_preset=name, applied_run_id=run.id)
        out = self.get_autotune(tid)
        self.bus.emit("autotune_applied", session_id=int(r["session_id"]), autotune=out.model_dump(mode="json"))
        return AutotuneApplied(autotune=out, preset=saved, run=run)

    def _interrupted_autotunes(self) -> None:
        """On start: jobs left queued / running by the last process are marked failed."""
        for r in self.store.autotune_rows():
            if r["status"] in ("queued", "running"):
                self.store.update_autotune(
                    int(r["id"]), status="failed", error="interrupted: the server stopped during the job",
                    finished_at=time.time(),
                )

    # ---- the job ----------------------------------------------------------------------------
    def _prepare_autotune_session(self, tid: int, sid: int, objective: str) -> tuple[Path, Path | None]:
        """The job's session folder (module doc) and its labels file (labels objective)."""
        folder = self._autotune_dir(tid) / "session"
        if folder.exists():
            shutil.rmtree(folder)
        frames = folder / "frames"
        frames.mkdir(parents=True)
        sensor = self._sensor(sid)
        n = self.store.frame_count(sid)
        width = len(str(max(0, n - 1)))
        for i in range(n):
            src = self.store.frame_path(sid, i)
            dst = frames / f"{i:0{width}d}.png"
            try:
                os.link(src, dst)
            except OSError:
                shutil.copyfile(src, dst)
        (folder / "session.json").write_text(
            json.dumps({"sensor": sensor.model_dump(mode="json"), "frames": n}), encoding="utf-8"
        )
        if objective == "gt":
            with open(folder / "ground_truth.csv", "w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh, lineterminator="\n")
                w.writerow(("frame", "t", "id", "x", "y", "vx", "vy", "visible"))
                for g in self.store.ground_truth(sid):
                    w.writerow([g["frame"], g["frame"] * sensor.frame_interval, g["id"], g["x"], g["y"], g["vx"], g["vy"], g["visible"]])
            return folder, None
        labelled = self._scorable_labelled_runs(sid)
        src_run = max(labelled, key=lambda k: (labelled[k], k))
        labels = self._labels_map(src_run)
        path = folder / "labels.csv"
        with open(path, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(("t", "id", "x", "y", "label"))
            for t, pts in sorted(self._points(src_run).items()):
                for p in pts:
                    w.writerow([p["frame"] * sensor.frame_interval, t, p["x"], p["y"], labels.get(t, "")])
        return folder, path

    def _autotune_job(self, job: Job, tid: int) -> None:
        from pipeline.tune.objective import ObjectiveConfig
        from pipeline.tune.study import TrialEvent, TuneJob, run_tuning

        r = self.store.autotune_row(tid)
        sid = int(r["session_id"])
        if job.cancelled:
            if self._closed:
                self._end_autotune(tid, sid, "failed", "interrupted: the server stopped before the job started")
            else:
                self._end_autotune(tid, sid, "cancelled", None)
            return
        self.store.update_autotune(tid, status="running")
        self.bus.emit("autotune_started", session_id=sid, autotune_id=tid)
        history: list[dict[str, Any]] = []
        best: float | None = None
        try:
            config = json.loads(r["config"])
            folder, labels = self._prepare_autotune_session(tid, sid, str(r["objective"]))
            tj = TuneJob(
                sessions=(str(folder),), out_dir=str(self._autotune_dir(tid) / "study"),
                objective=ObjectiveConfig(kind=r["objective"], metric=r["metric"]),
                trials=int(r["budget"]), base_params=Params.model_validate(config["base_params"]),
                labels=(str(labels),) if labels is not None else None, limit=config.get("limit"),
                seed=int(config.get("seed", 0)), ray=None,
            )

            def progress(ev: TrialEvent) -> None:
                nonlocal best
                t = ev.trial
                if t.state == "complete" and t.value is not None and (best is None or t.value > best):
                    best = t.value
                history.append({
                    "number": t.number, "state": t.state, "value": t.value, "best_so_far": best,
                    "objective_noise_share": t.noise_id_share, "values": t.values, "error": t.error,
                })
                self.store.update_autotune(
                    tid, trials_done=ev.done, best_value=ev.best_value, best_number=ev.best_number,
                    history=json.dumps(history),
                )
                self.bus.emit(
                    "autotune_progress", session_id=sid, autotune_id=tid, done=ev.done, budget=ev.budget,
                    best_value=ev.best_value, trial=history[-1],
                )

            result = run_tuning(tj, progress=progress, cancel=job.cancel_event)
        except Exception as exc:  # noqa: BLE001 - the job records why it failed
            log.exception("auto-tune job %d failed", tid)
            self._end_autotune(tid, sid, "failed", f"{type(exc).__name__}: {exc}")
            return
        have_best = result.best_number is not None
        self.store.update_autotune(
            tid, best_value=result.best_value, best_number=result.best_number,
            best_values=json.dumps(result.best_values),
            best_params=result.best_params.model_dump_json() if have_best else None,
        )
        if result.cancelled and self._closed:
            self._end_autotune(tid, sid, "failed", "interrupted: the server stopped during the job")
            return
        self._end_autotune(tid, sid, "cancelled" if result.cancelled else "done", None)

    def _end_autotune(self, tid: int, sid: int, status: str, error: str | None) -> None:
        try:
            self.store.update_autotune(tid, status=status, error=error, finished_at=time.time())
            out = self.get_autotune(tid).model_dump(mode="json")
        except Exception:  # noqa: BLE001 - e.g. the session deleted meanwhile
            log.warning("could not record the end of auto-tune job %d", tid, exc_info=True)
            return
        self.bus.emit("autotune_done", session_id=sid, autotune_id=tid, status=status, autotune=out)
