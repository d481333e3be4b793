"""Issue 23 items 3, 4 and 5 in a real headless Chromium, each on a session of its own (an
upload of the sample's frames: 4 tracks with the default params): the labelled noise-ID share
is the same figure in the Label tab, the Metrics tab and ``/api/runs/{id}/metrics``; the
exports the Label tab links to (downloaded as a user does) hold every track row with its label
(pedestrian / noise / unsure / empty) and the MOTChallenge rows; labels survive a re-run with
changed Tune controls as carried suggestions (counted, accepted or changed in the GUI)."""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest

from tests.e2e.conftest import LiveServer, chromium_page, screenshot
from tests.e2e.test_dashboard import control_id, dismiss_notice, open_tab, poll, wait_viewer
from tests.e2e.uploads import private_server, sample_zip, track_points, upload_session, wait_run

pytestmark = pytest.mark.e2e

#: the labels of the uploaded run's four tracks (1 pedestrian, 2 noise, 1 unsure)
LABELLING = {1: "pedestrian", 2: "noise", 3: "noise", 4: "unsure"}


@dataclass
class Labelled:
    """The module's own server, its session (an upload of the sample's frames), the session's
    first run and one viewer page on it (the tests below share it: a viewer load is the slow
    part)."""

    server: LiveServer
    sid: int
    rid: int
    page: Any


@pytest.fixture(scope="module")
def labelled(live_server: LiveServer, playwright_sync: Any, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Labelled]:
    frames = sample_zip(live_server)
    with private_server(tmp_path_factory.mktemp("e2e-labels")) as own:
        sid, rid = upload_session(own, "labels-e2e", frames)
        with chromium_page(playwright_sync, 1280, 900) as page:
            page.goto(f"{own.url}/viser/s/{sid}/")
            wait_viewer(page)
            dismiss_notice(page)
            yield Labelled(own, sid, rid, page)


def select_track(page: Any, tid: int) -> None:
    """Pick track ``tid`` in the Label tab's *Track* list; wait for its info line."""
    page.locator(f'[id="{control_id(page, "Track")}"]').click()
    page.get_by_role("option", name=str(tid), exact=True).click()
    page.get_by_text(re.compile(rf"ID {tid} · label:")).first.wait_for(timeout=30_000)


def mark_button(page: Any, label: str) -> Any:
    """The *Mark as* button of ``label`` (shown ``✓ label`` when it is the track's label)."""
    return page.locator("button").filter(has_text=re.compile(rf"^(✓ )?{label}$")).first


def marked(page: Any) -> list[str]:
    """The *Mark as* buttons that carry the current-label mark."""
    texts = [t.strip() for t in page.locator("button").filter(has_text=re.compile(r"^✓ ")).all_inner_texts()]
    return [t[2:] for t in texts]


def label_in_gui(live: LiveServer, page: Any, rid: int, tid: int, label: str) -> None:
    """Select ``tid``, click *Mark as* ``label``; wait for REST to hold it and the button to
    show it as the track's current label."""
    select_track(page, tid)
    mark_button(page, label).click()

    def stored() -> bool:
        labels = live.get(f"/api/runs/{rid}/labels")["labels"]
        return any(int(x["track_id"]) == tid and x["label"] == label for x in labels)

    poll(stored, 30, f"track {tid} labelled {label} through REST")
    poll(lambda: marked(page) == [label], 30, f"the Mark-as buttons marking {label}")


def download(page: Any, link_text: str) -> tuple[str, str]:
    """Click the Label tab's export link ``link_text``; (its href, the downloaded text)."""
    link = page.locator("a").filter(has_text=link_text).first
    href = link.get_attribute("href")
    with page.expect_download() as info:
        link.click()
    path = info.value.path()
    with open(path, encoding="utf-8") as fh:
        return str(href), fh.read()


def test_noise_share_agrees_and_exports_hold_every_row_with_its_label(labelled: Labelled) -> None:
    live_server, rid, page = labelled.server, labelled.rid, labelled.page
    pts = track_points(live_server, rid)
    assert sorted(pts) == [1, 2, 3, 4], sorted(pts)  # the sample's frames with the default params
    open_tab(page, "Label")
    page.get_by_text(f"Labels of run {rid}").first.wait_for(timeout=30_000)

    # 1 pedestrian, 2 noise (item 9 too: Mark as shows the selected track's label)
    for tid, lab in ((1, "pedestrian"), (2, "noise"), (3, "noise")):
        label_in_gui(live_server, page, rid, tid, lab)
    select_track(page, 1)
    poll(lambda: marked(page) == ["pedestrian"], 30, "track 1's Mark-as showing pedestrian again")
    select_track(page, 4)
    poll(lambda: marked(page) == [], 30, "no Mark-as button marked for the unlabelled track 4")

    # item 4: the labelled dataset as the Label tab offers it, downloaded
    want = {1: "pedestrian", 2: "noise", 3: "noise", 4: ""}
    href, text = download(page, f"Export labelled dataset of run {rid} (CSV)")
    assert href == f"/api/runs/{rid}/export.csv"
    rows = list(csv.DictReader(io.StringIO(text)))
    assert sorted((int(r["id"]), int(r["frame"])) for r in rows) == sorted((t, int(p["frame"])) for t, ps in pts.items() for p in ps)
    assert {int(r["id"]): r["label"] for r in rows} == want
    assert {r["label_source"] for r in rows if r["label"]} == {"user"}
    assert {r["label_source"] for r in rows if not r["label"]} == {""}

    # the fourth track unsure: 1 pedestrian, 2 noise, 1 unsure -> 2 / 3 in every place
    label_in_gui(live_server, page, rid, 4, "unsure")
    counts = live_server.get(f"/api/runs/{rid}/metrics")["counts"]
    assert (counts["pedestrian"], counts["noise"], counts["unsure"]) == (1, 2, 1)
    assert counts["labelled_noise_share"] == pytest.approx(2 / 3)
    page.get_by_text(re.compile(r"4 tracks · 1 pedestrian · 2 noise · 1 unsure · 0 unlabelled")).first.wait_for(timeout=30_000)
    share_re = re.compile(r"noise-ID share:? (\S+) %", re.I)

    def shares(scope_text: str) -> list[str]:
        return share_re.findall(scope_text.replace("*", ""))

    label_text = page.locator("body").inner_text()
    assert shares(label_text) == ["66.7"], label_text
    open_tab(page, "Metrics")
    metrics = poll(
        lambda: (t := page.get_by_text(re.compile(r"^Labels: \d+ tracks .*labelled noise-ID share")).first).count() and t.inner_text(),
        30, "the Metrics tab's label line",
    )
    assert "1 pedestrian · 2 noise · 1 unsure" in metrics
    assert shares(metrics) == ["66.7"], metrics
    # one name for one figure: the ground-truth one (tracking table) is named apart
    tracking = live_server.get(f"/api/runs/{rid}/metrics")["tracking"] or {}
    assert "noise_id_share" not in tracking

    # the CSV again with the unsure label, and the MOTChallenge text
    open_tab(page, "Label")
    _, text = download(page, f"Export labelled dataset of run {rid} (CSV)")
    assert {int(r["id"]): r["label"] for r in csv.DictReader(io.StringIO(text))} == LABELLING
    _, tracks_csv = download(page, "tracks.csv")
    assert {int(r["id"]): r["label"] for r in csv.DictReader(io.StringIO(tracks_csv))} == LABELLING
    href, mot = download(page, "MOTChallenge (mot.txt)")
    assert href == f"/api/runs/{rid}/mot.txt"
    lines = mot.splitlines()
    want_rows = sorted((int(p["frame"]) + 1, t, p) for t, ps in pts.items() for p in ps)
    assert len(lines) == len(want_rows)
    for line, (frame, tid, p) in zip(lines, want_rows, strict=True):
        f = line.split(",")
        assert len(f) == 10, line
        assert (int(f[0]), int(f[1])) == (frame, tid)
        x, y = float(p["x"]), float(p["y"])
        assert [float(v) for v in f[2:6]] == pytest.approx([x - 0.25, y - 0.25, 0.5, 0.5], abs=1e-4)
        assert float(f[6]) == (1.0 if p["status"] == "confirmed" else 0.5)
        assert [float(v) for v in f[7:10]] == pytest.approx([x, y, 0.0], abs=1e-4)
    screenshot(page, "labels_exports")


def test_labels_carried_to_a_rerun_from_the_tune_tab_then_accepted_or_changed(labelled: Labelled) -> None:
    live_server, sid, rid, page = labelled.server, labelled.sid, labelled.rid, labelled.page
    old = track_points(live_server, rid)
    # run 1 labelled in the GUI (the test above did it; alone, this test does it itself)
    open_tab(page, "Label")
    have = {int(x["track_id"]): x["label"] for x in live_server.get(f"/api/runs/{rid}/labels")["labels"]}
    for tid, lab in LABELLING.items():
        if have.get(tid) != lab:
            label_in_gui(live_server, page, rid, tid, lab)
    before = {int(r["id"]) for r in live_server.get(f"/api/sessions/{sid}/runs")}

    # re-tune in the Tune tab: red_min 5 -> 4 (one slider step down) re-runs on change
    open_tab(page, "Tune")
    thumb = page.locator(f'[id="{control_id(page, "red_min")}"] [role=slider]')
    poll(lambda: thumb.get_attribute("aria-valuenow") == "5", 30, "red_min showing the run's 5")
    thumb.focus()
    page.keyboard.press("ArrowLeft")
    assert thumb.get_attribute("aria-valuenow") == "4"

    def new_run() -> dict[str, Any] | None:
        runs = [r for r in live_server.get(f"/api/sessions/{sid}/runs") if int(r["id"]) not in before]
        return runs[-1] if runs else None

    run = poll(new_run, 30, "a re-run after moving red_min")
    rid2 = int(run["id"])
    assert run["params"]["detect"]["pats"]["red_min"] == 4
    wait_run(live_server, rid2)
    page.get_by_text(f"Run {rid2} done.").first.wait_for(timeout=60_000)

    # the new run's tracks have other IDs: carried by following the labelled tracks in space and time
    new = track_points(live_server, rid2)
    assert sorted(new) != sorted(old)
    sugg = poll(lambda: live_server.get(f"/api/runs/{rid2}/suggestions"), 30, "labels carried to the re-run")
    by_track = {int(s["track_id"]): s for s in sugg}
    assert all(s["status"] == "carried" and int(s["source_run_id"]) == rid for s in sugg)
    assert all(s["label"] == LABELLING[int(s["source_track_id"])] for s in sugg)
    renamed = [s for s in sugg if int(s["track_id"]) != int(s["source_track_id"])]
    assert renamed, f"every carried label kept its track id: {sugg}"
    assert live_server.get(f"/api/runs/{rid2}/labels")["labels"] == []  # suggestions, not labels

    open_tab(page, "Label")
    n = len(sugg)
    page.get_by_text(f"Labels of run {rid2}").first.wait_for(timeout=30_000)
    page.get_by_text(re.compile(rf"{n} labels carried from earlier runs: {n} waiting, 0 accepted, 0 changed")).first.wait_for(timeout=30_000)

    # accept one carried label (a renamed track): its info says carried, from where
    a = renamed[0]
    ta = int(a["track_id"])
    select_track(page, ta)
    page.get_by_text(re.compile(rf"Carried: {a['label']} \(from run {rid} track {a['source_track_id']}")).first.wait_for(timeout=30_000)
    accept = page.get_by_role("button", name="Accept carried label", exact=True)
    accept.click()

    def status_of(tid: int) -> str:
        return str(next(s["status"] for s in live_server.get(f"/api/runs/{rid2}/suggestions") if int(s["track_id"]) == tid))

    poll(lambda: status_of(ta) == "accepted", 30, f"track {ta}'s carried label accepted")
    poll(lambda: marked(page) == [a["label"]], 30, "Mark as showing the accepted label")
    # change another: Mark as a different label
    b = next(s for s in sugg if int(s["track_id"]) != ta)
    tb = int(b["track_id"])
    other = "unsure" if b["label"] != "unsure" else "noise"
    label_in_gui(live_server, page, rid2, tb, other)
    poll(lambda: status_of(tb) == "changed", 30, f"track {tb}'s carried label changed")
    labels2 = {int(x["track_id"]): x["label"] for x in live_server.get(f"/api/runs/{rid2}/labels")["labels"]}
    assert labels2 == {ta: a["label"], tb: other}
    page.get_by_text(re.compile(rf"{n} labels carried from earlier runs: {n - 2} waiting, 1 accepted, 1 changed")).first.wait_for(timeout=30_000)
    # the export of the new run: user labels, the pending carried ones marked so, the rest empty
    _, text = download(page, f"Export labelled dataset of run {rid2} (CSV)")
    got = {int(r["id"]): (r["label"], r["label_source"]) for r in csv.DictReader(io.StringIO(text))}
    want = {t: ("", "") for t in new}
    want.update({int(s["track_id"]): (s["label"], "carried") for s in sugg})
    want.update({ta: (a["label"], "user"), tb: (other, "user")})
    assert got == want
    assert by_track.keys() <= new.keys()
    screenshot(page, "labels_carried")
