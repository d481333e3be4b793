"""``python -m pipeline batch SESSION... --params P --out DIR [--ray [ADDRESS]]``.

Re-processes many sessions with one params file, one task per session (in-process one after
the other, or in parallel on Ray: `pipeline.tune.executor`). Each session's outputs go to
``DIR/NAME/`` (``detections.csv``, ``tracks.csv``, ``summary.json``, as ``track`` writes
them; NAME is the session folder's name or the zip's stem, ``NAME-2``... when two sessions
share a name). A session that fails is reported with its error and the others finish.
``DIR/batch_summary.csv`` and the printed table hold one row per session: status, frames,
track IDs, wall seconds, and HOTA / IDF1 when the session has a ``ground_truth.csv``. The exit
code is 1 when any session failed.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from pipeline.argtypes import positive_int
from pipeline.config import Params


@dataclass(frozen=True)
class BatchRow:
    """One session of a batch. status: ok or failed; error: the failure (one line);
    hota / idf1: scores against the session's ground truth (None without one); seconds:
    wall time of the task."""

    session: str
    out: str
    status: str
    frames: int = 0
    track_ids: int = 0
    hota: float | None = None
    idf1: float | None = None
    seconds: float = 0.0
    error: str | None = None


def process_session(session: str, params_json: str, out_dir: str, limit: int | None) -> dict[str, Any]:
    """The batch task: run one session and write its outputs (plain data in and out)."""
    from pipeline.runner import run_session, write_session_outputs

    t0 = time.perf_counter()
    params = Params.model_validate_json(params_json)
    run = run_session(session, params, limit=limit)
    write_session_outputs(run, out_dir, params, session)
    res: dict[str, Any] = {"frames": run.n_frames, "track_ids": len(run.track_ids), "hota": None, "idf1": None}
    gt_csv = Path(session) / "ground_truth.csv"
    if gt_csv.is_file():
        from pipeline.metrics.tracking import evaluate, load_ground_truth, session_fov
        from pipeline.tune.objective import tracks_frame

        gt = load_ground_truth(gt_csv)
        s = evaluate(tracks_frame(run.tracks), gt[gt["frame"] < run.n_frames], 0.5, session_fov(gt_csv))
        res["hota"], res["idf1"] = round(s.hota, 4), round(s.idf1, 4)
    res["seconds"] = time.perf_counter() - t0
    return res


def output_names(sessions: Sequence[str | Path]) -> list[str]:
    """Output folder names: each session's name (zip: its stem), ``-2``, ``-3``... on repeats."""
    seen: dict[str, int] = {}
    out: list[str] = []
    for s in sessions:
        p = Path(s)
        name = p.stem if p.suffix.lower() == ".zip" else (p.name or "session")
        seen[name] = seen.get(name, 0) + 1
        out.append(name if seen[name] == 1 else f"{name}-{seen[name]}")
    return out


def run_batch(
    sessions: Sequence[str | Path],
    params: Params,
    out_dir: str | Path,
    executor: Any = None,
    limit: int | None = None,
    progress: Callable[[BatchRow, int, int], None] | None = None,
) -> list[BatchRow]:
    """Process every session (module doc) and write ``out_dir/batch_summary.csv``.

    executor: a `pipeline.tune.executor` executor (default: in-process). progress: called
    with (row, finished count, total) as each session ends. Returns the rows in the order of
    ``sessions``; failures are rows with status ``failed``, never exceptions.
    """
    from pipeline.outputs import check_output_folder
    from pipeline.tune.executor import LocalExecutor

    out = check_output_folder(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ex = executor if executor is not None else LocalExecutor()
    names = output_names(sessions)
    params_json = params.model_dump_json()
    pending = list(range(len(sessions)))
    active: dict[Any, int] = {}
    rows: dict[int, BatchRow] = {}
    while pending or active:
        while pending and len(active) < ex.slots:
            i = pending.pop(0)
            active[ex.submit(process_session, str(sessions[i]), params_json, str(out / names[i]), limit)] = i
        handle, outcome = ex.wait_any(list(active))
        i = active.pop(handle)
        target = str(out / names[i])
        if outcome.error is not None:
            row = BatchRow(str(sessions[i]), target, "failed", error=outcome.error)
        else:
            v = outcome.value
            row = BatchRow(str(sessions[i]), target, "ok", v["frames"], v["track_ids"], v["hota"], v["idf1"], v["seconds"])
        rows[i] = row
        if progress is not None:
            progress(row, len(rows), len(sessions))
    ordered = [rows[i] for i in range(len(sessions))]
    with (out / "batch_summary.csv").open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=[f.name for f in fields(BatchRow)])
        w.writeheader()
        for r in ordered:
            w.writerow({k: ("" if v is None else v) for k, v in asdict(r).items()})
    return ordered


def format_table(rows: Sequence[BatchRow]) -> str:
    """The summary as an aligned text table."""
    head = ("session", "status", "frames", "track IDs", "HOTA", "IDF1", "seconds")
    body = [
        (
            Path(r.session).name, r.status, str(r.frames), str(r.track_ids),
            "" if r.hota is None else f"{r.hota:.3f}", "" if r.idf1 is None else f"{r.idf1:.3f}",
            f"{r.seconds:.1f}",
        )
        for r in rows
    ]
    widths = [max(len(h), *(len(b[k]) for b in body)) if body else len(h) for k, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(b, widths, strict=True)) for b in body]
    for r in rows:
        if r.error:
            lines.append(f"failed: {r.session}: {r.error}")
    return "\n".join(lines)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from pipeline.tune.cli import add_ray_argument

    p = sub.add_parser(
        "batch",
        help="re-process many sessions with one params file (in parallel on Ray with --ray)",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
    )
    p.add_argument("sessions", nargs="+", type=Path, metavar="SESSION")
    p.add_argument("--params", type=Path, default=None, help="params file (default: package defaults)")
    p.add_argument("--out", required=True, type=Path, help="output folder (one sub-folder per session)")
    p.add_argument("--limit", type=positive_int, default=None, help="first N frames of each session only")
    add_ray_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pipeline.track.cli import load_params
    from pipeline.tune.cli import ray_target
    from pipeline.tune.executor import make_executor

    params = load_params(args.params)
    ex = make_executor(ray_target(args), args.workers)
    t0 = time.perf_counter()

    def show(row: BatchRow, k: int, n: int) -> None:
        extra = f"{row.frames} frames, {row.track_ids} track IDs" if row.status == "ok" else str(row.error)
        print(f"[{k}/{n}] {row.session}: {row.status} ({extra}, {row.seconds:.1f} s)", file=sys.stderr)

    try:
        rows = run_batch(args.sessions, params, args.out, ex, args.limit, show)
    finally:
        ex.close()
    wall = time.perf_counter() - t0
    print(format_table(rows))
    n_ok = sum(r.status == "ok" for r in rows)
    print(
        f"{args.out}: {n_ok}/{len(rows)} sessions ok in {wall:.1f} s on {ex.name} "
        f"({60.0 * len(rows) / wall:.1f} sessions/min); summary {Path(args.out) / 'batch_summary.csv'}",
        file=sys.stderr,
    )
    return 0 if n_ok == len(rows) else 1
