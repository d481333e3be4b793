"""Re-record the quality gate's figures: ``.venv/bin/python -m tests.quality.record``.

Measures every case of `tests.quality.gate.CASES` and writes ``tests/quality/expected.json``;
prints old -> new for each figure so the change can be read (and explained in the commit).
"""

from __future__ import annotations

import json
import sys

from tests.quality.gate import CASES, EXPECTED, METRICS, TOLERANCE, measure


def main() -> int:
    old = json.loads(EXPECTED.read_text())["cases"] if EXPECTED.is_file() else {}
    cases: dict[str, dict[str, float]] = {}
    for case in CASES:
        got = measure(case)
        cases[case.name] = got
        before = old.get(case.name, {})
        moves = ", ".join(f"{m} {before.get(m, float('nan')):.4f} -> {got[m]:.4f}" for m in METRICS)
        print(f"{case.name}: {moves}", file=sys.stderr)
    doc = {
        "about": "tracking quality gate (tests/quality/gate.py); re-record: .venv/bin/python -m tests.quality.record",
        "tolerance": TOLERANCE,
        "cases": cases,
    }
    EXPECTED.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {EXPECTED}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
