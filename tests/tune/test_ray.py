"""The same batch and tuning jobs on a local Ray of 2 workers (one Ray for the module)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from pipeline.batch import run_batch
from pipeline.config import Params
from pipeline.tune.executor import RayExecutor
from pipeline.tune.study import TuneJob, run_tuning

from .conftest import true_params
from .test_batch import batch_sessions, check_rows

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def ray_2() -> Iterator[RayExecutor]:
    ex = RayExecutor(None, num_cpus=2)
    try:
        yield ex
    finally:
        ex.close()
    import ray

    assert not ray.is_initialized()


def test_batch_on_ray_reports_the_bad_session(ray_2: RayExecutor, tmp_path: Path) -> None:
    assert ray_2.slots == 2
    params = Params.model_validate({"predictor": {"kind": "cv"}})
    rows = run_batch(batch_sessions(tmp_path / "in"), params, tmp_path / "out", ray_2, limit=12)
    check_rows(rows, tmp_path / "out")


def test_tune_on_ray_runs_trials_in_parallel(ray_2: RayExecutor, truth_session: Path, tmp_path: Path) -> None:
    # job.ray = "local" finds the Ray already running and uses it (and leaves it running)
    job = TuneJob(sessions=(str(truth_session),), out_dir=str(tmp_path / "t"), trials=2,
                  base_params=true_params(), include=("tracker.kalman.confirm_hits",), ray="local")
    res = run_tuning(job)
    assert res.executor == "ray (2 workers)"
    assert sorted(t.number for t in res.trials) == [0, 1]
    assert all(t.state == "complete" for t in res.trials)
    assert (res.best_number, res.best_value) == (0, 1.0)
    # the same trial values score the same as in-process
    by_hits = {t.values["tracker.kalman.confirm_hits"]: t.value for t in res.trials}
    assert by_hits[3.0] == 1.0 and all(v is not None and v < 1.0 for k, v in by_hits.items() if k != 3.0)
