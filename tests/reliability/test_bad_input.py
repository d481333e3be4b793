"""Bad input: each answers a clear 4xx naming the problem, and nothing already stored is lost
(files, rows and labels are compared with a snapshot taken before; the DB passes
``PRAGMA integrity_check``)."""

from __future__ import annotations

import io
import json
import struct
import zipfile
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
from starlette.websockets import WebSocketDisconnect

from pipeline.frames import decode_png
from pipeline.predict.dataset import TrackDataError, read_tracks_csv
from tests.app.conftest import make_zip
from tests.reliability.conftest import Seeded, assert_nothing_lost, snapshot

H, W = 350, 600


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def bomb_png(width: int, height: int) -> bytes:
    """A valid-looking PNG whose header claims width x height 8-bit gray pixels (~all zeros:
    the IDAT holds only a few compressed rows, a real decoder would allocate w*h bytes)."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    idat = zlib.compress(b"\x00" * (width + 1) * 4, 9)
    return b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr) + png_chunk(b"IDAT", idat) + png_chunk(b"IEND", b"")


def encode(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    assert ok
    return bytes(buf.tobytes())


def post_files(s: Seeded, files: list[tuple[str, bytes]], name: str = "bad") -> tuple[int, str]:
    r = s.client.post(
        "/api/sessions/upload",
        files=[("files", (fn, data, "application/octet-stream")) for fn, data in files],
        data={"name": name},
    )
    return r.status_code, r.json().get("detail", "") if r.headers["content-type"].startswith("application/json") else r.text


def zip_of(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for n, d in members.items():
            zf.writestr(n, d)
    return buf.getvalue()


def lying_zip(real_size: int, claimed: int) -> bytes:
    """A zip whose one member inflates to ``real_size`` bytes but whose local header and
    central directory both claim ``claimed`` (a zip bomb that lies about its size)."""
    raw = zip_of({"rec/f0.png": b"\x00" * real_size})
    data = bytearray(raw)
    loc = data.find(b"PK\x03\x04")
    struct.pack_into("<I", data, loc + 22, claimed)  # local header: uncompressed size
    cen = data.find(b"PK\x01\x02")
    struct.pack_into("<I", data, cen + 24, claimed)  # central directory: uncompressed size
    return bytes(data)


# ---- frames: not PNG, empty, truncated, wrong size, converted ------------------------------
def test_bad_png_files_name_the_file_and_store_nothing(seeded: Seeded, frames: list[bytes]) -> None:
    before = snapshot(seeded.settings.data_dir)
    cases = [
        ([("notes.png", b"this is not an image")], 422, "notes.png: not a PNG file"),
        ([("empty.png", b"")], 422, "empty.png: empty file (0 bytes)"),
        ([("cut.png", frames[0][:20])], 422, "cut.png: truncated PNG"),
        ([("cut2.png", frames[0][: len(frames[0]) // 2])], 422, "cut2.png: PNG data could not be decoded"),
        ([("small.png", encode(np.zeros((50, 100), np.uint8)))], 422, "small.png: image is 100 x 50 px, expected 600 x 350"),
        # one bad file among good ones: the whole upload is refused
        ([("a.png", frames[0]), ("b.png", b"GIF89a....")], 422, "b.png: not a PNG file"),
    ]
    for files, status, message in cases:
        got, detail = post_files(seeded, files)
        assert (got, message in detail) == (status, True), (files[-1][0], got, detail)
        assert_nothing_lost(seeded, before)


def test_decompression_bomb_refused_from_the_header(seeded: Seeded) -> None:
    """A 40 000 x 40 000 px header (1.6 G px) is refused before any decoding: the same bytes
    with a broken IDAT give the same pixel-limit answer, so the decoder never ran."""
    before = snapshot(seeded.settings.data_dir)
    bomb = bomb_png(40_000, 40_000)
    assert len(bomb) < 2000
    for data in (bomb, bomb[:-40] + b"\x00" * 40):
        got, detail = post_files(seeded, [("bomb.png", data)])
        assert got in (413, 422) and "bomb.png" in detail and "pixel limit" in detail, detail
        assert "40000 x 40000" in detail
    assert_nothing_lost(seeded, before)
    # the stream path applies the same limit
    sid = seeded.client.post("/api/sessions", json={"name": "live-bomb"}).json()["id"]
    r = seeded.client.post(f"/api/sessions/{sid}/frames", content=bomb)
    assert r.status_code in (413, 422) and "pixel limit" in r.json()["detail"]
    assert seeded.client.get(f"/api/sessions/{sid}").json()["frame_count"] == 0


def test_16_bit_and_rgb_frames_are_converted_with_a_warning(seeded: Seeded, frames: list[bytes]) -> None:
    gray = decode_png(frames[1], "f1")
    deep = encode(gray.astype(np.uint16) * 257)
    rgb = encode(np.dstack([gray, gray, gray]))
    r = seeded.client.post(
        "/api/sessions/upload",
        files=[("files", ("a.png", deep, "image/png")), ("files", ("b.png", rgb, "image/png"))],
        data={"default_run": "false", "name": "converted"},
    )
    assert r.status_code == 201, r.text
    warnings = r.json()["warnings"]
    assert any("a.png: 16-bit image converted to 8-bit" in w for w in warnings), warnings
    assert any("b.png: RGB image converted to grayscale" in w for w in warnings), warnings
    sid = r.json()["session"]["id"]
    for i in (0, 1):  # stored as 8-bit gray, same pixels as the source
        png = seeded.client.get(f"/api/sessions/{sid}/frames/{i}").content
        img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
        assert img.dtype == np.uint8 and img.shape == (H, W)
        assert np.array_equal(img, gray)


# ---- zips: traversal names, bombs, member counts -------------------------------------------
@pytest.mark.parametrize(
    "member",
    ["../evil.png", "rec/../../evil.png", "/tmp/evil.png", "C:/evil.png", "..\\evil.png", "\\evil.png"],
)
def test_zip_traversal_names_refused(seeded: Seeded, frames: list[bytes], member: str) -> None:
    before = snapshot(seeded.settings.data_dir)
    data = zip_of({"rec/f0.png": frames[0], member: frames[1]})
    got, detail = post_files(seeded, [("rec.zip", data)])
    assert got == 422 and repr(member) in detail and "absolute or parent path" in detail, detail
    assert_nothing_lost(seeded, before)
    assert not list(seeded.settings.data_dir.parent.rglob("evil.png")) and not Path("/tmp/evil.png").exists()


def test_file_names_are_never_paths(seeded: Seeded, frames: list[bytes]) -> None:
    """PNG uploads named like paths are stored under integer names inside the data dir; the
    client's name is kept as data only."""
    r = seeded.client.post(
        "/api/sessions/upload",
        files=[("files", ("../../../outside.png", frames[0], "image/png")),
               ("files", ("/etc/passwd2.png", frames[1], "image/png"))],
        data={"default_run": "false", "name": "../../escape"},
    )
    assert r.status_code == 201, r.text
    sid = r.json()["session"]["id"]
    root = seeded.settings.data_dir.parent
    assert not list(root.rglob("outside.png")) and not Path("/etc/passwd2.png").exists()
    stored = sorted(p.name for p in (seeded.settings.data_dir / "sessions" / str(sid) / "frames").iterdir())
    assert stored == ["0.png", "1.png"]
    assert r.json()["session"]["name"] == "../../escape"
    # a sensor-style name or path in ?name= on the stream endpoint is data too
    r = seeded.client.post(f"/api/sessions/{sid}/frames", params={"name": "../../x/../[2025-06-01 12-30-05-250].png"}, content=frames[2])
    assert r.status_code == 201 and r.json()["name"] == "[2025-06-01 12-30-05-250].png"
    assert not list(root.rglob("[[]2025*"))


def test_zip_bombs_and_member_counts(seeded: Seeded, frames: list[bytes]) -> None:
    s = seeded.settings
    before = snapshot(s.data_dir)
    # more members than max_zip_members (50), from the central directory
    many = zip_of({f"rec/f{i}.png": b"x" for i in range(s.max_zip_members + 1)})
    got, detail = post_files(seeded, [("many.zip", many)])
    assert got == 413 and "max_zip_members=50" in detail, detail
    # declared total above max_zip_uncompressed_bytes (8 MiB), from the central directory:
    # 9 MiB of zeros compress to ~9 KiB
    big = zip_of({"rec/f0.png": b"\x00" * (9 * 1024 * 1024)})
    assert len(big) < 64 * 1024
    got, detail = post_files(seeded, [("big.zip", big)])
    assert got == 413 and "max_zip_uncompressed_bytes" in detail, detail
    # a member that lies about its size (claims 1 KiB, inflates to 6 MiB): caught while reading
    liar = lying_zip(6 * 1024 * 1024, 1024)
    got, detail = post_files(seeded, [("liar.zip", liar)])
    assert 400 <= got < 500 and "liar.zip" in detail, (got, detail)
    # corrupt compressed data
    good = bytearray(zip_of({"rec/f0.png": frames[0], "rec/f1.png": frames[1]}))
    start = good.find(b"PK\x03\x04") + 30 + len("rec/f0.png")
    good[start + 10 : start + 200] = bytes(190)
    got, detail = post_files(seeded, [("corrupt.zip", bytes(good))])
    assert 400 <= got < 500 and "corrupt.zip" in detail, (got, detail)
    # starts like a zip, is not one
    got, detail = post_files(seeded, [("fake.zip", b"PK\x03\x04" + b"\x00" * 100)])
    assert got == 422 and "fake.zip: not a readable zip file" in detail, detail
    assert_nothing_lost(seeded, before)


def test_size_and_count_limits(seeded: Seeded, frames: list[bytes]) -> None:
    s = seeded.settings
    before = snapshot(s.data_dir)
    # one request above max_upload_bytes (4 MiB)
    got, detail = post_files(seeded, [("huge.png", b"\x89PNG\r\n\x1a\n" + bytes(5 * 1024 * 1024))])
    assert got == 413 and "max_upload_bytes" in detail, detail
    # more frames than max_frames_per_session (40)
    data = make_zip([frames[i % len(frames)] for i in range(s.max_frames_per_session + 1)])
    got, detail = post_files(seeded, [("long.zip", data)])
    assert got == 413 and "max_frames_per_session=40" in detail, detail
    # one frame above max_frame_bytes (512 KiB), posted to a stream
    sid = seeded.client.post("/api/sessions", json={"name": "live-limits"}).json()["id"]
    before = snapshot(s.data_dir)
    r = seeded.client.post(f"/api/sessions/{sid}/frames", content=b"\x89PNG" + bytes(600 * 1024))
    assert r.status_code == 413 and "max_frame_bytes" in r.json()["detail"]
    assert_nothing_lost(seeded, before)


# ---- timestamps --------------------------------------------------------------------------
def test_duplicate_timestamps_in_an_upload(seeded: Seeded, frames: list[bytes]) -> None:
    before = snapshot(seeded.settings.data_dir)
    # the same name in two folders
    data = zip_of({"a/[2025-06-01 12-30-05-250].png": frames[0], "b/[2025-06-01 12-30-05-250].png": frames[1]})
    got, detail = post_files(seeded, [("dup.zip", data)])
    assert got == 422 and "duplicate frame names: [2025-06-01 12-30-05-250].png" in detail, detail
    # two names, one timestamp
    data = zip_of({"[2025-06-01 12-30-05-250].png": frames[0], "[2025-06-01 12-30-05-250].PNG": frames[1]})
    got, detail = post_files(seeded, [("dup2.zip", data)])
    assert got in (409, 422) and "2025-06-01" in detail and "12:30:05.25" in detail.replace("12-30-05-250", "12:30:05.25"), detail
    # a stray name among sensor-named frames would space every frame evenly and hide the gap
    data = zip_of({"[2025-06-01 12-30-05-250].png": frames[0], "[2025-06-01 12-30-09-000].png": frames[1], "x.png": frames[2]})
    got, detail = post_files(seeded, [("mixed.zip", data)])
    assert got == 422 and "1 of 3 frame names are not the sensor's" in detail and "x.png" in detail, detail
    assert_nothing_lost(seeded, before)


def test_stream_timestamps_duplicate_out_of_order_and_gaps(seeded: Seeded, frames: list[bytes]) -> None:
    """Times on a stream must increase: a repeated or earlier time answers 409 naming both
    times (nothing stored); a gap is accepted and the frame keeps its real time."""
    c = seeded.client
    sid = c.post("/api/sessions", json={"name": "live-times"}).json()["id"]
    for i, t in enumerate((0.0, 0.25, 0.5)):
        r = c.post(f"/api/sessions/{sid}/frames", params={"t": t, "wait": True}, content=frames[i])
        assert r.status_code == 201, r.text
    before = snapshot(seeded.settings.data_dir)
    r = c.post(f"/api/sessions/{sid}/frames", params={"t": 0.5}, content=frames[3])
    assert r.status_code == 409 and "t=0.5 s is not after the last frame's t=0.5 s" in r.json()["detail"]
    r = c.post(f"/api/sessions/{sid}/frames", params={"t": 0.3}, content=frames[3])
    assert r.status_code == 409 and "t=0.3 s" in r.json()["detail"]
    for bad in ("nan", "inf", "-inf"):
        r = c.post(f"/api/sessions/{sid}/frames", params={"t": bad}, content=frames[3])
        assert r.status_code == 422 and "t" in r.text, (bad, r.text)
    r = c.post(f"/api/sessions/{sid}/frames", params={"timestamp": "not a date"}, content=frames[3])
    assert r.status_code == 422 and "timestamp" in r.text
    assert snapshot(seeded.settings.data_dir) == before
    # a 4.5 s gap (the sensor paused): accepted, processed with the real time
    r = c.post(f"/api/sessions/{sid}/frames", params={"t": 5.0, "wait": True}, content=frames[4])
    assert r.status_code == 201, r.text
    assert r.json()["t"] == 5.0 and r.json()["result"]["t"] == 5.0
    r = c.post(f"/api/sessions/{sid}/frames", params={"wait": True}, content=frames[5])
    assert r.json()["t"] == pytest.approx(5.25)  # no time given: previous + 1 / frame rate
    assert c.get(f"/api/sessions/{sid}/frames").json()["times"] == [0.0, 0.25, 0.5, 5.0, 5.25]
    # sensor-style names give the time; a repeated name-time is refused the same way
    sid2 = c.post("/api/sessions", json={"name": "named"}).json()["id"]
    for name in ("[2025-06-01 12-30-05-000].png", "[2025-06-01 12-30-05-250].png"):
        assert c.post(f"/api/sessions/{sid2}/frames", params={"name": name}, content=frames[0]).status_code == 201
    r = c.post(f"/api/sessions/{sid2}/frames", params={"name": "[2025-06-01 12-30-05-250].png"}, content=frames[1])
    assert r.status_code == 409 and "t=0.25 s" in r.json()["detail"]


def test_gap_is_tracked_with_the_real_dt(seeded: Seeded, frames: list[bytes]) -> None:
    """After a gap the tracker predicts with the real elapsed time: the same frames streamed
    with a 1.25 s gap give different track states than without one."""
    c = seeded.client
    outs = []
    for name, times in (("even", [0.25 * i for i in range(12)]), ("gap", [0.25 * i for i in range(8)] + [3.0 + 0.25 * i for i in range(4)])):
        sid = c.post("/api/sessions", json={"name": name}).json()["id"]
        res = []
        for i, t in enumerate(times):
            r = c.post(f"/api/sessions/{sid}/frames", params={"t": t, "wait": True}, content=frames[i])
            assert r.status_code == 201, r.text
            res.append(r.json()["result"])
        assert [x["t"] for x in res] == times
        outs.append(res)
    def tracks(res: list[dict[str, object]]) -> list[str]:
        return [json.dumps(x["tracks"], sort_keys=True) for x in res]

    assert tracks(outs[0][:8]) == tracks(outs[1][:8])  # identical before the gap
    assert any(x["tracks"] for x in outs[0][:8])
    assert tracks(outs[0][8:]) != tracks(outs[1][8:])  # the 1 s gap changes the track states


# ---- CSV imports -------------------------------------------------------------------------
GT_HEADER = "frame,t,id,x,y,vx,vy,visible"


@pytest.mark.parametrize(
    ("csv_text", "message"),
    [
        ("frame,t,id,x,y\n0,0,1,0.5,1.0\n", "ground_truth.csv: missing columns vx, vy, visible"),
        (f"{GT_HEADER}\n0,0,1,nan,1.0,0,0,1\n", "ground_truth.csv line 2: non-finite value"),
        (f"{GT_HEADER}\n0,0,1,0.5,1.0,0,0,1\n1,0.25,1,abc,1.0,0,0,1\n", "ground_truth.csv line 3"),
        (f"{GT_HEADER}\n0,0,1,0.5,,0,0,1\n", "ground_truth.csv line 2"),
    ],
)
def test_ground_truth_csv_errors(seeded: Seeded, frames: list[bytes], csv_text: str, message: str) -> None:
    before = snapshot(seeded.settings.data_dir)
    data = make_zip(frames[:3], extra={"ground_truth.csv": csv_text.encode()})
    got, detail = post_files(seeded, [("gt.zip", data)])
    assert got == 422 and message in detail, detail
    assert_nothing_lost(seeded, before)


@pytest.mark.parametrize(
    ("csv_text", "message"),
    [
        ("t,id,x\n0,1,0.5\n", "missing column(s) y"),
        ("t,id,x,y\n0,1,nan,1\n", "line 2"),
        ("t,id,x,y\n0,1,0.5,1\n0.25,1,,1\n", "line 3"),
        ("t,id,x,y,vx\n0,1,0.5,1,0\n", "only one of the columns vx, vy"),
        ("", "empty file"),
    ],
)
def test_pipeline_tracks_csv_errors(tmp_path: Path, csv_text: str, message: str) -> None:
    """The CSV reader of ``python -m pipeline predict`` / train names the file, line and column."""
    p = tmp_path / "tracks.csv"
    p.write_text(csv_text)
    with pytest.raises(TrackDataError) as err:
        read_tracks_csv(p)
    assert str(p) in str(err.value) and message in str(err.value), str(err.value)


def test_session_json_errors(seeded: Seeded, frames: list[bytes]) -> None:
    before = snapshot(seeded.settings.data_dir)
    for text, message in ((b"{not json", "not valid JSON"), (b'{"sensor": {"width": -3}}', "invalid sensor")):
        got, detail = post_files(seeded, [("s.zip", make_zip(frames[:2], extra={"session.json": text}))])
        assert got == 422 and "session.json" in detail and message in detail, detail
    r = seeded.client.post(
        "/api/sessions/upload", files=[("files", ("a.png", frames[0], "image/png"))],
        data={"default_run": "false", "name": "s", "sensor": '{"width": "wide"}'},
    )
    assert r.status_code == 422 and "sensor.width" in r.json()["detail"]
    assert_nothing_lost(seeded, before)


# ---- params, ids ---------------------------------------------------------------------------
def test_unknown_and_out_of_range_params(seeded: Seeded) -> None:
    c, sid = seeded.client, seeded.sid
    before = snapshot(seeded.settings.data_dir)
    cases = [
        ("/api/params/validate", {"detect": {"nope": 1}}, "detect.nope"),
        ("/api/params/validate", {"detect": {"pats": {"red_min": 0}}}, "detect.pats.red_min"),
        ("/api/params/validate", {"detect": {"pats": {"red_min": "many"}}}, "detect.pats.red_min"),
        ("/api/params/validate", {"tracker": {"kind": "psychic"}}, "tracker.kind"),
        ("/api/params/validate", {"predictor": {"model_path": "/etc/passwd"}}, "predictor.model_path"),
        (f"/api/sessions/{sid}/runs", {"params": {"detect": {"pats": {"red_min": 999}}}}, "params.detect.pats.red_min"),
        (f"/api/sessions/{sid}/runs", {"params": {"detect": {"exclusion": {"mask_path": "../../x.png"}}}}, "mask_path"),
        (f"/api/sessions/{sid}/runs", {"bogus": 1}, "bogus"),
    ]
    for path, body, field in cases:
        r = c.post(path, json=body)
        assert r.status_code == 422, (path, body, r.text)
        fields = [e["field"] for e in r.json()["detail"]]
        assert any(field in f for f in fields), (body, fields)
    r = c.put(f"/api/sessions/{sid}/live", json={"params": {"detect": {"pats": {"red_min": -1}}}})
    assert r.status_code == 422 and "red_min" in r.text
    r = c.get(f"/api/runs/{seeded.rid}/results", params={"start": -1})
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "start"
    r = c.get(f"/api/runs/{seeded.rid}/results", params={"start": 5, "stop": 2})
    assert r.status_code == 422 and "start=5, stop=2" in r.json()["detail"]
    r = c.post(f"/api/sessions/{sid}/runs", json={"preset": "missing"})
    assert r.status_code == 404 and "preset 'missing' not found" in r.json()["detail"]
    assert_nothing_lost(seeded, before)


def test_unknown_ids(seeded: Seeded) -> None:
    c, sid, rid = seeded.client, seeded.sid, seeded.rid
    before = snapshot(seeded.settings.data_dir)
    for method, path, message in [
        ("GET", "/api/sessions/999", "session 999 not found"),
        ("DELETE", "/api/sessions/999", "session 999 not found"),
        ("GET", "/api/sessions/999/frames", "session 999 not found"),
        ("GET", f"/api/sessions/{sid}/frames/999", f"frame 999 of session {sid} not found"),
        ("GET", "/api/runs/999", "run 999 not found"),
        ("GET", "/api/runs/999/tracks", "run 999 not found"),
        ("GET", "/api/runs/999/labels", "run 999 not found"),
        ("POST", "/api/runs/999/cancel", "run 999 not found"),
        ("GET", "/api/presets/nope", "preset 'nope' not found"),
    ]:
        r = c.request(method, path)
        assert r.status_code == 404 and message in r.json()["detail"], (path, r.text)
    r = c.put(f"/api/runs/{rid}/labels/9999", json={"label": "noise"})
    assert r.status_code == 404 and f"track 9999 not found in run {rid}" in r.json()["detail"]
    r = c.put(f"/api/runs/{rid}/labels", json={"labels": {"9999": "noise", str(next(iter(seeded.labels))): "noise"}})
    assert r.status_code == 404  # all or nothing: the known track keeps its label
    tid = next(iter(seeded.labels))
    r = c.put(f"/api/runs/{rid}/labels/{tid}", json={"label": "cat"})
    assert r.status_code == 422 and "label" in r.text
    for path in (f"/api/sessions/{2**63}", "/api/sessions/abc", "/api/runs/-1"):
        r = c.get(path)
        assert r.status_code == 422 and r.json()["detail"][0]["field"] in ("sid", "rid"), (path, r.text)
    # accepted, then closed with 4404 and the reason (a close before the accept is a bare 403)
    with pytest.raises(WebSocketDisconnect) as closed, c.websocket_connect("/api/sessions/999/stream") as ws:
        ws.receive_text()
    assert closed.value.code == 4404 and "session 999 not found" in closed.value.reason
    assert_nothing_lost(seeded, before)


def test_bad_stream_messages_keep_the_socket(seeded: Seeded, frames: list[bytes]) -> None:
    """On the websocket a bad frame or meta message answers an error and the socket stays
    usable; only good frames are stored."""
    c = seeded.client
    sid = c.post("/api/sessions", json={"name": "ws"}).json()["id"]
    with c.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        ws.send_text("{not json")
        first = ws.receive_json()
        assert first["type"] == "error" and first["status"] == 422 and "text message: not JSON" in first["detail"]
        ws.send_bytes(b"")
        ws.send_bytes(b"not a png")
        ws.send_text(json.dumps({"t": "soon"}))
        ws.send_bytes(frames[0])
        seen: list[dict[str, object]] = []
        while not any(m.get("type") == "processed" for m in seen):
            seen.append(ws.receive_json())
        errs = [m for m in seen if m["type"] == "error"]
        assert [m["status"] for m in errs] == [422, 422, 422], seen
        assert "empty file" in str(errs[0]["detail"]) and "not a PNG" in str(errs[1]["detail"])
        assert "t: expected a number" in str(errs[2]["detail"])
        stored = [m for m in seen if m["type"] == "stored"]
        assert [m["index"] for m in stored] == [0]
    assert c.get(f"/api/sessions/{sid}").json()["frame_count"] == 1


def test_upload_errors_say_what_the_file_is_and_name_the_field(seeded: Seeded, frames: list[bytes]) -> None:
    """An empty zip is a zip without frames (not "not a PNG"); a text file named .zip is "not a
    zip"; the zip's ground_truth.csv / session.json are named ``<zip>:<member>`` and the sensor
    field with the refused value; a form sensor that is not JSON has no dangling dot."""
    before = snapshot(seeded.settings.data_dir)
    empty = io.BytesIO()
    zipfile.ZipFile(empty, "w").close()
    assert empty.getvalue()[:4] == b"PK\x05\x06"  # an empty zip is only its end record
    bad_gt = make_zip(frames[:2], extra={"ground_truth.csv": b"frame,t,id\n0,0,1\n"})
    bad_sj = make_zip(frames[:2], extra={"session.json": b'{"sensor": {"frame_rate_hz": 0}}'})
    cases = [
        ("empty.zip", empty.getvalue(), "empty.zip: the zip holds no .png frames"),
        ("fake.zip", b"just some text\n", "fake.zip: not a zip file"),
        ("gt.zip", bad_gt, "gt.zip:ground_truth.csv: missing columns x, y, vx, vy, visible"),
        ("sj.zip", bad_sj, "sj.zip:session.json: invalid sensor.frame_rate_hz: Input should be greater than 0 (got 0)"),
    ]
    for fname, data, message in cases:
        got, detail = post_files(seeded, [(fname, data)])
        assert got == 422 and message in detail, (fname, got, detail)
        assert "not a PNG" not in detail
    r = seeded.client.post(
        "/api/sessions/upload", files=[("files", ("a.png", frames[0], "image/png"))],
        data={"default_run": "false", "name": "s", "sensor": "{bad"},
    )
    assert r.status_code == 422 and r.json()["detail"].startswith("sensor: Invalid JSON"), r.text
    r = seeded.client.post(
        "/api/sessions/upload", files=[("files", ("a.png", frames[0], "image/png"))],
        data={"default_run": "false", "name": "s", "sensor": '{"frame_rate_hz": -1}'},
    )
    assert r.status_code == 422 and r.json()["detail"] == "sensor.frame_rate_hz: Input should be greater than 0 (got -1)", r.text
    assert_nothing_lost(seeded, before)
