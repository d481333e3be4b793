"""Tracking quality gate: MOTA / IDF1 / HOTA of short committed sessions through the whole
pipeline are pinned to recorded values within ``TOLERANCE`` (tests/quality/gate.py). A change
that moves them fails here and is re-recorded on purpose: ``.venv/bin/python -m tests.quality.record``."""

from __future__ import annotations

import pytest

from tests.quality.gate import CASES, METRICS, TOLERANCE, Case, load_expected, measure


def test_every_case_is_recorded() -> None:
    assert sorted(load_expected()) == sorted(c.name for c in CASES), "re-record: .venv/bin/python -m tests.quality.record"


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_tracking_quality_is_pinned(case: Case) -> None:
    want = load_expected()[case.name]
    got = measure(case)
    moved = {m: (want[m], got[m]) for m in METRICS if abs(got[m] - want[m]) > TOLERANCE}
    assert not moved, (
        f"{case.name}: {', '.join(f'{m} {a:.4f} -> {b:.4f}' for m, (a, b) in moved.items())} "
        f"(tolerance {TOLERANCE}); if the change is intended: .venv/bin/python -m tests.quality.record"
    )
