"""The services facade used in-process by the dashboard: progress events, pixel layers, cache."""

from __future__ import annotations

import time

import numpy as np
import pytest

from app.cache import FrameCache
from app.events import Event
from app.services import Services, UploadFile
from app.settings import Settings
from pipeline.frames import Frame
from pipeline.runner import FrameResult, Pipeline
from tests.app.conftest import N_FRAMES


class SlowPipeline(Pipeline):
    """The real pipeline, 0.1 s slower per frame (runs and live backlogs that last a while)."""

    def process(self, frame: Frame) -> FrameResult:
        time.sleep(0.1)
        return super().process(frame)


def test_upload_progress_and_layers(settings: Settings, png_frames: list[bytes]) -> None:
    svc = Services.open(settings)
    svc.start()
    try:
        events: list[Event] = []
        svc.bus.subscribe(events.append, kinds={"upload_progress", "session_created", "run_progress", "run_done"})
        up = svc.import_upload("s", [UploadFile(f"{i}.png", d) for i, d in enumerate(png_frames)], upload_id="u1")
        prog = [e.payload for e in events if e.kind == "upload_progress"]
        assert {p["upload_id"] for p in prog} == {"u1"}
        assert prog[-1] == {"upload_id": "u1", "stage": "done", "done": N_FRAMES, "total": N_FRAMES}
        assert [p["stage"] for p in prog if p["done"] == N_FRAMES] == ["validating", "storing", "done"]
        sid = up.session.id
        run = svc.wait_run(svc.create_run(sid).id)
        done_ev = [e for e in events if e.kind == "run_done"]
        assert done_ev and done_ev[-1].run_id == run.id and done_ev[-1].payload["run"]["status"] == "done"
        assert [e for e in events if e.kind == "run_progress"][-1].payload == {"done": N_FRAMES, "total": N_FRAMES}
        # pixel layers recomputed with the run's params agree with the stored vector results
        for index in (7, 8, 3):  # forwards, then a jump back (replay)
            layers = svc.frame_layers(run.id, index)
            stored = svc.frame_result(run.id, index)
            assert stored is not None and layers.index == index
            assert [(t.id, t.x, t.y) for t in layers.tracks] == [(t.id, t.x, t.y) for t in stored.tracks]
            assert layers.detection.scores.shape == (350, 600)
        img = svc.frame_image(sid, 5)
        assert img.dtype == np.uint8 and img.shape == (350, 600)
    finally:
        svc.close()


def test_frame_cache_lru() -> None:
    def frames(n: int) -> list[Frame]:
        return [Frame(index=i, t=0.25 * i, image=np.zeros((10, 10), np.uint8)) for i in range(n)]

    cache = FrameCache(max_bytes=250)
    loads: list[int] = []

    def loader(sid: int, n: int):  # type: ignore[no-untyped-def]
        def load() -> list[Frame]:
            loads.append(sid)
            return frames(n)

        return load

    assert len(cache.get(1, loader(1, 1))) == 1
    assert len(cache.get(2, loader(2, 1))) == 1
    cache.get(1, loader(1, 1))  # hit, 1 becomes most recent
    cache.get(3, loader(3, 1))  # 300 bytes > 250: evicts 2 (least recent)
    assert loads == [1, 2, 3] and sorted(cache.cached_sessions()) == [1, 3]
    cache.append(3, Frame(index=1, t=0.25, image=np.zeros((10, 10), np.uint8)))
    assert len(cache.get(3, loader(3, 1))) == 2
    cache.append(3, Frame(index=5, t=2.0, image=np.zeros((10, 10), np.uint8)))  # gap: dropped
    assert 3 not in cache.cached_sessions()


def test_user_runs_start_before_background_runs(settings: Settings, png_frames: list[bytes]) -> None:
    from app.jobs import BACKGROUND_PRIORITY

    svc = Services.open(settings)  # one worker
    try:
        sid = svc.import_upload("s", [UploadFile(f"{i}.png", d) for i, d in enumerate(png_frames)]).session.id
        first = svc.create_run(sid)  # occupies the worker
        background = svc.create_run(sid, name="default", priority=BACKGROUND_PRIORITY)
        user = svc.create_run(sid, name="slider")
        b, u = svc.wait_run(background.id), svc.wait_run(user.id)
        svc.wait_run(first.id)
        assert b.status == u.status == "done"
        assert u.started_at is not None and b.started_at is not None and u.started_at < b.started_at
    finally:
        svc.close()


def test_batch_run_two_stages_store_what_process_gives(settings: Settings, png_frames: list[bytes]) -> None:
    """The batch run overlaps prediction + storing (writer thread) with the next frame's
    detection (`Pipeline.detect_track` / `finish`); its stored results equal a plain
    `Pipeline.process` loop, and a pipeline without the split (only ``process``) stores the same."""
    from app.results import frame_result_dict
    from app.schemas import FrameResultOut
    from pipeline.config import Params
    from pipeline.runner import Pipeline

    class ProcessOnly:
        def __init__(self, sensor: object, params: Params) -> None:
            self.p = Pipeline(sensor, params)  # type: ignore[arg-type]

        def process(self, frame: Frame) -> object:
            return self.p.process(frame)

    params = Params.model_validate({"detect": {"pats": {"red_min": 6}}})
    stored: list[list[dict[str, object]]] = []
    for factory in (None, ProcessOnly):
        svc = Services.open(settings.model_copy(update={"data_dir": settings.data_dir / str(len(stored))}), pipeline_factory=factory)
        svc.start()
        try:
            sid = svc.import_upload("s", [UploadFile(f"{i}.png", d) for i, d in enumerate(png_frames)]).session.id
            run = svc.wait_run(svc.create_run(sid, params=params).id)
            assert run.status == "done" and run.done == N_FRAMES
            if factory is None:
                assert run.timings["cpu_s_front"] > 0 and run.timings["cpu_s_writer"] > 0
                ref = Pipeline(svc._sensor(sid), params)
                want = [FrameResultOut.model_validate(frame_result_dict(ref.process(f))).model_dump(mode="json") for f in svc.session_frames(sid)]
            got = [f.model_dump(mode="json") for f in svc.results(run.id).frames]
            stored.append(got)
        finally:
            svc.close()
    strip = [[{k: v for k, v in d.items() if k != "timings_ms"} for d in run_] for run_ in [*stored, want]]
    assert strip[0] == strip[2] and strip[1] == strip[2]
    assert any(d["tracks"] for d in strip[0])


def test_live_result_listeners_get_the_full_results(settings: Settings, png_frames: list[bytes]) -> None:
    """`subscribe_live_results`: each live frame's decoded image and full `FrameResult` (pixel
    layers) reach the listener, on the live worker, after the frame is stored and published."""
    svc = Services.open(settings)
    svc.start()
    try:
        sid = svc.create_session("live").id
        got: list[tuple[int, int, tuple[int, ...], tuple[int, ...]]] = []
        unsubscribe = svc.subscribe_live_results(
            sid, lambda rid, frame, res: got.append((rid, res.index, frame.image.shape, res.detection.red_mask.shape))
        )
        for i in range(3):
            out = svc.add_frame(sid, png_frames[i], t=0.25 * i, wait=True)
            assert out.result is not None and out.result.index == i
        rid = svc.live_run_id(sid)
        # the listener runs on the live worker after the result is handed back to add_frame,
        # so the last call may still be on its way
        deadline = time.monotonic() + 10.0
        while len(got) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert got == [(rid, i, (350, 600), (350, 600)) for i in range(3)]
        unsubscribe()
        svc.add_frame(sid, png_frames[3], t=0.75, wait=True)
        assert len(got) == 3
    finally:
        svc.close()


def test_bundled_profiles_become_presets_once(settings: Settings) -> None:
    from pipeline.config import Params
    from pipeline.detect.profiles import list_profiles, load_profile

    svc = Services.open(settings)
    try:
        names = list_profiles()
        assert "tracking_tuned" in names
        assert svc.register_profile_presets() == names
        got = {p.name: p.params for p in svc.list_presets()}
        assert sorted(got) == names
        tuned = Params.model_validate(got["tracking_tuned"])
        assert tuned == load_profile("tracking_tuned") and tuned.detect.split.enabled
        # a deleted (or edited) profile preset is left alone on the next start
        svc.delete_preset("tracking_tuned")
        assert svc.register_profile_presets() == []
        assert [p.name for p in svc.list_presets()] == [n for n in names if n != "tracking_tuned"]
    finally:
        svc.close()


@pytest.mark.parametrize("load_sees_it", [False, True])
def test_frame_cache_load_overlapping_a_stored_frame_is_not_kept(load_sees_it: bool) -> None:
    """A frame stored while the session's frames load (its append finds no entry) must not be
    missing from the cached list, whether the load read it or not, and nothing loads twice."""
    img = np.zeros((10, 10), np.uint8)
    cache = FrameCache(max_bytes=10_000)
    calls: list[int] = []

    def load() -> list[Frame]:
        calls.append(1)
        cache.append(1, Frame(index=3, t=0.75, image=img))  # a streamed frame is stored now
        n = 4 if load_sees_it else 3
        return [Frame(index=i, t=0.25 * i, image=img) for i in range(n)]

    got = cache.get(1, load)
    assert [f.index for f in got] == [0, 1, 2, 3] and len(calls) == 1
    assert len(cache.get(1, load)) == 4 and len(calls) == 1  # now a hit
    cache.append(1, Frame(index=4, t=1.0, image=img))  # and the entry keeps growing
    assert len(cache.get(1, load)) == 5


def test_two_producers_reach_the_live_pipeline_in_index_order(settings: Settings, png_frames: list[bytes]) -> None:
    """Frames posted from two threads at once: every frame is processed, in index order, and
    none fails with an out-of-order time."""
    import threading

    svc = Services.open(settings)
    svc.start()
    try:
        sid = svc.create_session("two-producers").id
        failed: list[Event] = []
        svc.bus.subscribe(failed.append, kinds={"frame_failed"})
        order: list[int] = []
        svc.subscribe_live_results(sid, lambda rid, frame, res: order.append(res.index))
        barrier = threading.Barrier(2)

        def produce(k: int) -> None:
            barrier.wait()
            for i in range(k, 16, 2):
                svc.add_frame(sid, png_frames[i])

        threads = [threading.Thread(target=produce, args=(k,)) for k in (0, 1)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        deadline = time.monotonic() + 30.0
        while len(order) < 16 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert failed == []
        assert order == list(range(16))
    finally:
        svc.close()


def test_delete_while_streaming_leaves_no_live_run_behind(settings: Settings, png_frames: list[bytes]) -> None:
    """A session deleted while a producer still streams: no live pipeline survives for it and
    the producer gets not-found, never a frame stored into a deleted session."""
    import threading

    from app.services import NotFound

    svc = Services.open(settings)
    svc.start()
    try:
        sid = svc.create_session("deleted").id
        svc.add_frame(sid, png_frames[0], wait=True)
        errors: list[str] = []
        sent: list[int] = []
        stop = threading.Event()

        def produce() -> None:
            i = 1
            while not stop.is_set():  # streams until the session is gone
                try:
                    svc.add_frame(sid, png_frames[i % N_FRAMES], t=0.25 * i)
                except NotFound as exc:
                    errors.append(str(exc))
                    return
                sent.append(i)
                i += 1

        th = threading.Thread(target=produce)
        th.start()
        deadline = time.monotonic() + 10.0
        while len(sent) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        svc.delete_session(sid)
        th.join(10.0)
        stop.set()
        assert sent and errors and "not found" in errors[0]  # the producer was cut off by the delete
        assert svc.live_run_id(sid) is None and sid not in svc._live
        assert sid not in [s.id for s in svc.list_sessions()]
        assert not svc.store.frames_dir(sid).exists()
    finally:
        svc.close()


def test_delete_drops_a_queued_run_without_waiting_for_it(settings: Settings, png_frames: list[bytes]) -> None:
    """The only worker is busy with another session's slow run: deleting a session whose run
    is still queued neither waits for it nor answers 409."""
    svc = Services.open(settings, pipeline_factory=SlowPipeline)
    svc.start()
    try:
        files = [UploadFile(f"{i}.png", d) for i, d in enumerate(png_frames)]
        a = svc.import_upload("a", files).session.id
        b = svc.import_upload("b", files).session.id
        ra = svc.create_run(a).id
        rb = svc.create_run(b).id
        deadline = time.monotonic() + 10.0
        while svc.get_run(ra).status != "running" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert svc.get_run(ra).status == "running" and svc.get_run(rb).status == "queued"
        # run a needs 2 s more: waiting for the queued run b would end in a 409 after 1 s
        svc.delete_session(b, job_timeout_s=1.0)
        assert b not in [s.id for s in svc.list_sessions()] and svc.jobs.get(rb) is None
        assert svc.wait_run(ra).status == "done"  # the other session's run is untouched
    finally:
        svc.close()


def test_a_live_params_change_answers_every_queued_frame(settings: Settings, png_frames: list[bytes]) -> None:
    """Frames still queued when the live params change are dropped from the old run, and each
    gets frame_failed, so a stream client hears about every frame it sent."""
    from pipeline.config import Params
    svc = Services.open(settings, pipeline_factory=SlowPipeline)
    svc.start()
    try:
        sid = svc.create_session("live-change").id
        events: list[Event] = []
        svc.bus.subscribe(events.append, kinds={"frame_processed", "frame_failed"})
        for i in range(8):
            svc.add_frame(sid, png_frames[i], t=0.25 * i)
        svc.set_live_params(sid, Params.model_validate({"predictor": {"kind": "cv"}}))
        answered = sorted(int(e.payload["index"]) for e in events)
        assert answered == list(range(8))  # each frame once: processed, or failed when dropped
        failed = [e for e in events if e.kind == "frame_failed"]
        assert failed and all("stopped before this frame was processed" in e.payload["error"] for e in failed)
        assert svc.store.frame_count(sid) == 8  # all stored
    finally:
        svc.close()


def test_cancelling_the_live_run_ends_it_after_its_frames(settings: Settings, png_frames: list[bytes]) -> None:
    """POST /runs/{live}/cancel (the landing page's Stop): the frames already sent are
    processed, the run is done, the session no longer has a live run, and the next frame
    starts a new one."""
    svc = Services.open(settings)
    svc.start()
    try:
        sid = svc.create_session("stop-live").id
        for i in range(4):
            svc.add_frame(sid, png_frames[i], t=0.25 * i)
        rid = svc.live_run_id(sid)
        assert rid is not None
        run = svc.cancel_run(rid)
        assert run.status == "done" and run.done == 4 and svc.live_run_id(sid) is None
        assert svc.get_session(sid).live_run_id is None
        svc.add_frame(sid, png_frames[4], t=1.0, wait=True)
        assert svc.live_run_id(sid) not in (None, rid)
    finally:
        svc.close()


def test_labelled_runs_counts_each_runs_labelled_tracks_in_one_query(settings: Settings, png_frames: list[bytes]) -> None:
    """The Label tab's run note: tracks labelled per run of a session (a relabelled track counts
    once; runs without labels and other sessions' runs are absent)."""
    from app.store import NotFound

    svc = Services.open(settings)
    svc.start()
    try:
        files = [UploadFile(f"{i}.png", d) for i, d in enumerate(png_frames)]
        sid = svc.import_upload("a", files).session.id
        other = svc.import_upload("b", files).session.id
        r1 = svc.wait_run(svc.create_run(sid).id).id
        r2 = svc.wait_run(svc.create_run(sid).id).id
        r3 = svc.wait_run(svc.create_run(other).id).id
        assert svc.labelled_runs(sid) == {}
        svc.set_labels(r1, {1: "noise", 2: "pedestrian"})
        svc.set_label(r1, 1, "pedestrian")  # relabelled: still one track
        svc.set_label(r3, 1, "noise")
        assert svc.labelled_runs(sid) == {r1: 2} and r2 not in svc.labelled_runs(sid)
        assert svc.labelled_runs(other) == {r3: 1}
        with pytest.raises(NotFound, match="session 9999 not found"):
            svc.labelled_runs(9999)
    finally:
        svc.close()
