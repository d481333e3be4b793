"""Fuzz: schemathesis (property-based, from the app's own OpenAPI spec) against every operation
of the real app on a temp data dir (one seeded session, small limits). Bounded: a few
examples per operation, no deadline. Every response must be a non-5xx that conforms to the
spec (status code, content type, headers, body schema, invalid data rejected) with
schemathesis' default checks, except ``positive_data_acceptance``: the params / sensor models
check cross-field rules (min < max, red_min <= score_max, ...) and the labels body has
integer keys, which JSON Schema cannot express, so "schema-valid" data can rightly get a 422
naming the field (test_bad_input checks those answers)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis
from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, Phase, given, settings
from schemathesis.specs.openapi.checks import positive_data_acceptance

from app.main import create_app
from tests.app.conftest import make_zip
from tests.reliability.conftest import small_settings

MAX_EXAMPLES = 6


@pytest.fixture(scope="module")
def fuzz_app(tmp_path_factory: pytest.TempPathFactory, frames: list[bytes]) -> Iterator[FastAPI]:
    data: Path = tmp_path_factory.mktemp("fuzz") / "data"
    app = create_app(small_settings(data, max_frames_per_session=20, max_results_per_request=50))
    with TestClient(app) as c:  # seed: a session with frames and a finished run
        sid = c.post("/api/sessions/upload", files=[("files", ("a.zip", make_zip(frames[:6]), "application/zip"))], data={"default_run": "false", "name": "seed"}).json()["session"]["id"]
        rid = c.post(f"/api/sessions/{sid}/runs", json={}).json()["id"]
        c.app.state.services.wait_run(rid, timeout=120)  # type: ignore[attr-defined]
        yield app


def test_api_conforms_to_its_spec(fuzz_app: FastAPI) -> None:
    """Each operation gets ``MAX_EXAMPLES`` generated requests (valid and invalid data)."""
    api = schemathesis.openapi.from_asgi("/openapi.json", fuzz_app)
    failures: list[str] = []
    n_ops = 0
    for result in api.get_all_operations():
        op = result.ok()
        n_ops += 1

        @given(case=op.as_strategy())
        @settings(max_examples=MAX_EXAMPLES, deadline=None, derandomize=True, database=None,
                  suppress_health_check=list(HealthCheck), phases=[Phase.explicit, Phase.generate])
        def check(case: schemathesis.Case) -> None:
            case.call_and_validate(excluded_checks=[positive_data_acceptance])

        try:
            check()
        except (Exception, BaseExceptionGroup) as exc:  # noqa: BLE001 - collect every operation's failure (schemathesis raises a FailureGroup)
            failures.append(f"{op.label}: {type(exc).__name__}: {str(exc)[:1500]}")
    assert n_ops >= 25
    assert not failures, "\n\n".join(failures)
