"""Issue 24 item 4 in a real headless Chromium: the Tune tab's *Auto-tune* on a session of its
own (an upload of the sample's frames, three of its four tracks labelled): pick the objective
(labels) and a trial budget, start; progress, best so far and its plot appear; cancel stops a
long job; *Apply best* of a finished job saves a preset and re-runs the session with it, and
the viewer shows that run."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from tests.e2e.conftest import LiveServer, screenshot
from tests.e2e.test_dashboard import control_id, dismiss_notice, open_tab, poll, wait_viewer
from tests.e2e.uploads import private_server, sample_zip, upload_session, wait_run

pytestmark = pytest.mark.e2e

STATUS = re.compile(r"Auto-tune (\d+) \((\w+)\): (\w+), (\d+)/(\d+) trials(?:, best (-?[\d.]+) \(trial (\d+)\))?")


def status(frame: Any) -> re.Match[str] | None:
    """The Auto-tune status line, parsed (job id, objective, status, done, budget, best, trial)."""
    loc = frame.get_by_text(STATUS)
    if not loc.count():
        return None
    return STATUS.search(loc.first.inner_text())


def start(page: Any, objective: str, trials: int) -> int:
    """Pick ``objective`` and the trial budget, press *Start auto-tune*; the new job's id."""
    page.locator(f'[id="{control_id(page, "Objective")}"]').click()
    page.get_by_role("option", name=objective, exact=True).click()
    budget = page.locator("label").filter(has_text=re.compile("^Trial budget$")).first.locator("xpath=../../..").locator("input").first
    budget.fill(str(trials))
    budget.press("Enter")
    before = {m.group(1)} if (m := status(page)) else set()
    page.get_by_role("button", name="Start auto-tune", exact=True).click()
    m = poll(lambda: (s := status(page)) and s.group(1) not in before and s, 30, "the new job's status line")
    assert m.group(2) == objective and int(m.group(5)) == trials, m.group(0)
    return int(m.group(1))


def progress_value(page: Any) -> float:
    """The Auto-tune progress bar's value (%): the bar right after *Start auto-tune*."""
    start = page.get_by_role("button", name="Start auto-tune", exact=True)
    bar = start.locator("xpath=following::*[@role='progressbar'][1]")
    return float(bar.get_attribute("aria-valuenow") or "nan")


def test_autotune_start_progress_cancel_and_apply_best(
    live_server: LiveServer, open_browser: Callable[..., Any], tmp_path: Path
) -> None:
    frames = sample_zip(live_server)
    with private_server(tmp_path) as own:
        page = open_browser(1280, 1000)
        try:
            autotune_in_the_tune_tab(own, page, frames)
        finally:
            page.context.close()  # before its server stops


def autotune_in_the_tune_tab(server: LiveServer, page: Any, frames: bytes) -> None:
    sid, rid = upload_session(server, "autotune-e2e", frames)
    r = server.client.put(
        f"{server.url}/api/runs/{rid}/labels", json={"labels": {"1": "pedestrian", "2": "noise", "3": "noise"}}
    )
    r.raise_for_status()
    assert server.get(f"/api/sessions/{sid}/autotune/options")["default_objective"] == "labels"
    page.goto(f"{server.url}/viser/s/{sid}/")
    wait_viewer(page)
    dismiss_notice(page)
    open_tab(page, "Tune")
    page.get_by_text("Auto-tune", exact=True).first.click()  # the folder, closed by default
    page.get_by_role("button", name="Start auto-tune", exact=True).wait_for(state="visible")

    # a long job, cancelled once a trial is in: status cancelled, fewer trials than the budget
    long_id = start(page, "labels", 50)
    poll(lambda: (s := status(page)) and s.group(3) == "running" and int(s.group(4)) >= 1 and s.group(6), 120,
         "the long job running with a best so far")
    # its progress bar: the trials done of the budget (the status line and the bar move together)
    poll(lambda: (s := status(page)) and progress_value(page) == pytest.approx(100 * int(s.group(4)) / 50), 30,
         "the progress bar at the trials done / 50")
    assert 0 < progress_value(page) < 100
    cancel = page.get_by_role("button", name="Cancel auto-tune", exact=True)
    cancel.click()
    m = poll(lambda: (s := status(page)) and s.group(3) == "cancelled" and s, 60, "the job cancelled")
    job = server.get(f"/api/autotune/{long_id}")
    assert job["status"] == "cancelled" and 1 <= job["trials_done"] < 50
    assert int(m.group(4)) == job["trials_done"]
    cancel.wait_for(state="hidden")

    # a budget of 2: runs to the end; progress 100 %, the best of the two trials shown and plotted
    tid = start(page, "labels", 2)
    m = poll(lambda: (s := status(page)) and s.group(3) == "done" and s, 120, "the 2-trial job done")
    job = server.get(f"/api/autotune/{tid}")
    assert (job["status"], job["trials_done"], job["objective"]) == ("done", 2, "labels")
    assert len(job["history"]) == 2 and job["best_value"] == max(h["value"] for h in job["history"])
    assert float(m.group(6)) == pytest.approx(job["best_value"], abs=5e-4) and int(m.group(7)) == job["best_number"]
    poll(lambda: progress_value(page) == 100.0, 30, "the progress bar at 100 %")
    # the plot: its live legend at the last trial (the cursor at the right edge) reads the best
    plot = page.locator(".uplot").filter(has=page.locator(".u-title", has_text="Auto-tune: best so far")).first
    over = plot.locator(".u-over")
    ob = over.bounding_box()
    assert ob is not None
    last = max(int(h["number"]) for h in job["history"])

    def legend() -> dict[str, str] | None:
        over.hover(position={"x": ob["width"] - 1, "y": ob["height"] / 2})
        rows = plot.locator(".u-legend .u-series")
        got = {rows.nth(i).locator(".u-label").inner_text(): rows.nth(i).locator(".u-value").inner_text() for i in range(rows.count())}
        return got if got.get("trial") == str(last) else None

    got = poll(legend, 30, "the best-so-far plot's legend at the last trial")
    assert float(got["best so far"].replace(",", "")) == pytest.approx(job["best_value"], abs=5e-3), got

    # Apply best: a preset of the best params and a re-run with it, shown when done
    before = {int(r["id"]) for r in server.get(f"/api/sessions/{sid}/runs")}
    page.get_by_role("button", name="Apply best", exact=True).click()
    # the line says so (then the job's line: applied as that preset, the run)
    applied = re.compile(rf"Best params saved as preset autotune-{tid}; re-running \(run (\d+)\)|Applied as preset autotune-{tid} \(run (\d+)\)")
    page.get_by_text(applied).first.wait_for(timeout=30_000)
    preset = server.get(f"/api/presets/autotune-{tid}")
    for path, value in job["best_values"].items():
        node: Any = preset["params"]
        for key in path.split("."):
            node = node[key]
        assert node == pytest.approx(value), path
    new = [r for r in server.get(f"/api/sessions/{sid}/runs") if int(r["id"]) not in before]
    assert len(new) == 1
    run = wait_run(server, int(new[0]["id"]))
    assert run["params"] == preset["params"]
    assert server.get(f"/api/autotune/{tid}")["applied_preset"] == f"autotune-{tid}"
    open_tab(page, "View")
    shown = page.locator(f'[id="{control_id(page, "Run shown")}"]')
    poll(lambda: shown.input_value().startswith(f"run {run['id']} "), 60, f"run {run['id']} shown")
    screenshot(page, "autotune")
