// EchoTrack landing page: sessions list, upload with progress, live stream replay, embedded viewer.
// Plain JS, no external assets (works offline).
"use strict";

const $ = (sel) => document.querySelector(sel);
const state = { sessions: [], selected: null, live: null, runStatus: {} };

async function api(path, opts = {}) {
  const res = await fetch(path, opts);
  if (!res.ok) {
    let msg = `${res.status} ${res.statusText}`;
    try {
      const body = await res.json();
      msg = typeof body.detail === "string" ? body.detail : JSON.stringify(body.detail || body);
    } catch (_) { /* not JSON */ }
    throw new Error(msg);
  }
  const type = res.headers.get("content-type") || "";
  return type.includes("json") ? res.json() : res;
}

function esc(s) {
  return String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
}

async function refreshHealth() {
  const el = $("#health");
  try {
    const h = await api("/api/health");
    el.textContent = `server ${h.status} · v${h.version}`;
    el.className = "pill ok";
  } catch (e) {
    el.textContent = "server unreachable";
    el.className = "pill bad";
  }
}

async function refreshSessions() {
  let sessions;
  try {
    sessions = await api("/api/sessions");
  } catch (e) {
    return;
  }
  state.sessions = sessions;
  await Promise.all(sessions.map(async (s) => {
    // the live run still receiving the stream, else the newest run of any kind
    const rid = s.live_run_id ?? s.last_run_id ?? s.latest_run_id;
    if (rid == null) { state.runStatus[s.id] = null; return; }
    const prev = state.runStatus[s.id];
    if (prev && prev.id === rid && (prev.status === "done" || prev.status === "failed")) return;
    try { state.runStatus[s.id] = await api(`/api/runs/${rid}`); } catch (_) { /* ignore */ }
  }));
  renderSessions();
  renderLiveSources();
  if (state.selected == null && sessions.length) {
    const fromHash = parseInt((location.hash.match(/session=(\d+)/) || [])[1], 10);
    const pick = sessions.find((s) => s.id === fromHash) || sessions[0];
    selectSession(pick.id);
  }
}

function renderSessions() {
  const tbody = $("#sessions tbody");
  if (!state.sessions.length) {
    tbody.innerHTML = '<tr><td colspan="6">No sessions yet: upload one below.</td></tr>';
    return;
  }
  tbody.innerHTML = state.sessions.map((s) => {
    const run = state.runStatus[s.id];
    let status = "—";
    if (run && run.kind === "live" && run.status === "running") {
      // a live run has no end: its count of processed frames, not a share
      status = `<span class="badge live">live · ${run.done} frames</span>`;
    } else if (run) {
      const pct = run.status === "running" && run.total ? ` ${Math.min(100, Math.round(100 * run.done / run.total))}%` : "";
      status = `<span class="badge ${esc(run.status)}">${esc(run.status)}${pct}</span>`;
    }
    if (state.live && state.live.target === s.id) status = '<span class="badge live">streaming</span>';
    return `<tr class="session${s.id === state.selected ? " selected" : ""}" data-id="${s.id}" title="${esc(s.source)}">` +
      `<td>${esc(s.name)}</td><td class="num">${s.frame_count}</td><td>${s.has_ground_truth ? "yes" : ""}</td>` +
      `<td class="num">${s.run_count}</td><td>${status}</td>` +
      `<td><button class="small" data-del="${s.id}" title="Delete session">✕</button></td></tr>`;
  }).join("");
}

function renderLiveSources() {
  const sel = $("#live-source");
  const cur = sel.value;
  const opts = state.sessions.filter((s) => s.frame_count > 0 && s.source !== "stream");
  sel.innerHTML = opts.map((s) => `<option value="${s.id}">${esc(s.name)} (${s.frame_count} frames)</option>`).join("");
  if (cur && opts.some((s) => String(s.id) === cur)) sel.value = cur;
}

// Viewers are kept warm: each session's viewer is its own iframe (its own viser client and view
// state); switching shows the session's iframe and hides the others, so a session seen before
// (or pre-loaded in the background) shows at once, where it was left. At most maxWarm iframes
// live; the shown one has id="viewer". Each iframe loads a re-pointable viewer page ("slot",
// /viser/slot/{slot}/): a session with no iframe is shown by moving a booted iframe to it (POST
// /viser/slots/{slot}; its viser client reconnects to the new session, no page load and no
// client boot), preferring one only pre-loaded, then the least recently shown, then the shown
// one; a new iframe (a client boot, several seconds in software WebGL) is made only when none
// is there yet. The pre-loading then refills the iframes in the background.
// (window.viewerPolicy set before this script, e.g. by a benchmark, overrides these)
window.viewerPolicy = Object.assign({ maxWarm: 4, prewarm: true, reuse: true }, window.viewerPolicy || {});
const warm = new Map(); // session id -> iframe, most recently shown last

function viewerFrame(id) {
  const frame = document.createElement("iframe");
  frame.className = "viewer";
  frame.title = "EchoTrack viewer";
  frame.dataset.sid = String(id);
  frame.classList.add("off");
  $("#view").insertBefore(frame, $("#presenter-off"));
  warm.set(id, frame);
  api(`/viser/slots?session=${id}`, { method: "POST" }).then((r) => {
    frame.dataset.slot = r.slot;
    frame.src = `/viser/slot/${r.slot}/`;
  }).catch((e) => {
    console.warn(`viewer of session ${id}: ${e.message}`);
    if (warm.get(Number(frame.dataset.sid)) === frame) warm.delete(Number(frame.dataset.sid));
    frame.remove();
  });
  return frame;
}

// A booted iframe to move to session `id`: one only pre-loaded (never shown), else the least
// recently shown hidden one, else the shown one; null when none has loaded its page yet.
function spareFrame() {
  const ready = [...warm.values()].filter((f) => f.dataset.slot && f.dataset.loaded);
  const hidden = ready.filter((f) => f.classList.contains("off"));
  return hidden.find((f) => !f.dataset.shown) || hidden[0] || ready[0] || null;
}

function moveFrame(frame, id) {
  warm.delete(Number(frame.dataset.sid));
  frame.dataset.sid = String(id);
  delete frame.dataset.shown;
  warm.set(id, frame);
  try { frame.contentWindow.__echotrack = null; } catch (_) { /* not loaded */ }
  api(`/viser/slots/${frame.dataset.slot}?session=${id}`, { method: "POST" }).catch((e) => {
    console.warn(`moving a viewer to session ${id}: ${e.message}`);
    if (warm.get(id) === frame) warm.delete(id);
    frame.remove();
    if (state.selected === id) selectSession(id); // a new iframe instead
  });
  return frame;
}

function dropViewer(id) {
  const frame = warm.get(id);
  if (!frame) return;
  warm.delete(id);
  frame.remove(); // its websocket closes: the server drops that viewer
}

function trimWarm(keep) {
  for (const id of [...warm.keys()]) {
    if (warm.size <= viewerPolicy.maxWarm) break;
    if (id !== keep) dropViewer(id);
  }
}

function selectSession(id) {
  state.selected = id;
  history.replaceState(null, "", `#session=${id}`);
  let frame = warm.get(id);
  if (!frame) {
    const spare = viewerPolicy.reuse ? spareFrame() : null;
    frame = spare ? moveFrame(spare, id) : viewerFrame(id);
  }
  warm.delete(id);
  warm.set(id, frame); // most recently shown
  frame.dataset.shown = "1";
  for (const f of warm.values()) {
    const shown = f === frame;
    f.classList.toggle("off", !shown); // kept laid out (not display: none): it stays sized and connected
    f.id = shown ? "viewer" : `viewer-${f.dataset.sid}`;
  }
  trimWarm(id);
  showPresenter(false);
  $("#placeholder").hidden = true;
  $("#open-viewer").href = `/viser/s/${id}/`;
  renderSessions();
  prewarmSoon();
}

// Pre-load the viewers of the next sessions in the list, one at a time, once the shown one has
// loaded (so the first switch to them is instant too).
let prewarmTimer = null;
function prewarmSoon() {
  clearTimeout(prewarmTimer);
  prewarmTimer = setTimeout(prewarm, 3000);
}
function prewarm() {
  if (!viewerPolicy.prewarm) return;
  const shown = warm.get(state.selected);
  if (shown && !shown.dataset.loaded) { prewarmSoon(); return; }
  const next = state.sessions.find((s) => !warm.has(s.id) && s.frame_count > 0 && s.source !== "stream");
  if (!next || warm.size >= viewerPolicy.maxWarm) return;
  viewerFrame(next.id); // its page's load pre-loads the next one
}
document.addEventListener("load", (ev) => {
  const f = ev.target;
  if (!(f instanceof HTMLIFrameElement) || !f.classList.contains("viewer") || !f.getAttribute("src")) return;
  f.dataset.loaded = "1"; // the viewer page, not the about:blank an iframe starts with
  prewarmSoon();
}, true);

$("#sessions").addEventListener("click", async (ev) => {
  const del = ev.target.closest("[data-del]");
  if (del) {
    ev.stopPropagation();
    const id = parseInt(del.dataset.del, 10);
    const s = state.sessions.find((x) => x.id === id);
    if (!confirm(`Delete session "${s ? s.name : id}" and all its runs and labels?`)) return;
    try {
      await api(`/api/sessions/${id}`, { method: "DELETE" });
      dropViewer(id);
      if (state.selected === id) state.selected = null;
      await refreshSessions();
    } catch (e) { alert(`Delete failed: ${e.message}`); }
    return;
  }
  const row = ev.target.closest("tr.session");
  if (row) selectSession(parseInt(row.dataset.id, 10));
});

// ---- upload (XHR for upload progress)
$("#upload-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const files = $("#upload-files").files;
  const name = $("#upload-name").value.trim();
  const status = $("#upload-status");
  const bar = $("#upload-progress");
  if (!files.length || !name) return;
  const form = new FormData();
  form.append("name", name);
  for (const f of files) form.append("files", f, f.name);
  const xhr = new XMLHttpRequest();
  xhr.open("POST", "/api/sessions/upload");
  xhr.upload.onprogress = (e) => {
    if (e.lengthComputable) {
      bar.value = (100 * e.loaded) / e.total;
      status.textContent = `Uploading ${(e.loaded / 1e6).toFixed(1)} / ${(e.total / 1e6).toFixed(1)} MB`;
    }
  };
  xhr.upload.onload = () => { status.textContent = "Uploaded; the server is checking and storing the frames…"; };
  xhr.onload = async () => {
    status.classList.toggle("err", xhr.status >= 300);
    if (xhr.status >= 200 && xhr.status < 300) {
      const out = JSON.parse(xhr.responseText);
      const warn = out.warnings && out.warnings.length ? `\n${out.warnings.length} warning(s): ${out.warnings.slice(0, 3).join("; ")}` : "";
      status.textContent = `Session "${out.session.name}" created with ${out.session.frame_count} frames.${warn}`;
      bar.value = 100;
      await refreshSessions();
      selectSession(out.session.id);
      if (out.run) followRun(out.run.id, `Session "${out.session.name}": ${out.session.frame_count} frames.${warn}`);
    } else {
      let msg = xhr.statusText;
      try { const b = JSON.parse(xhr.responseText); msg = typeof b.detail === "string" ? b.detail : JSON.stringify(b.detail); } catch (_) { /* keep */ }
      status.textContent = `Upload failed (${xhr.status}): ${msg}`;
      bar.value = 0;
    }
  };
  xhr.onerror = () => { status.classList.add("err"); status.textContent = "Upload failed: network error"; };
  status.classList.remove("err");
  bar.value = 0;
  xhr.send(form);
});

// The default run an upload starts: its progress in the upload bar and status line until done.
async function followRun(rid, head) {
  const status = $("#upload-status");
  const bar = $("#upload-progress");
  for (;;) {
    let run;
    try { run = await api(`/api/runs/${rid}`); } catch (e) { status.textContent = `${head}\nDefault run ${rid}: ${e.message}`; return; }
    const pct = run.total ? Math.min(100, Math.round((100 * run.done) / run.total)) : 0;
    bar.value = pct;
    if (run.status === "done") { status.textContent = `${head}\nDefault run ${rid} done: shown in the viewer.`; bar.value = 100; refreshSessions(); return; }
    if (run.status === "failed" || run.status === "cancelled") {
      status.classList.add("err");
      status.textContent = `${head}\nDefault run ${rid} ${run.status}${run.error ? ": " + run.error : ""}`;
      return;
    }
    status.textContent = `${head}\nDefault run ${rid}: ${run.status} ${pct} % (${run.done}/${run.total || "?"} frames)`;
    await new Promise((r) => setTimeout(r, 500));
  }
}

// ---- live stream: replay a stored session's frames into a new session via POST frames
async function startLive() {
  const src = parseInt($("#live-source").value, 10);
  const rate = Math.max(0.5, Math.min(20, parseFloat($("#live-rate").value) || 4));
  const status = $("#live-status");
  status.classList.remove("err");
  const source = state.sessions.find((s) => s.id === src);
  if (!source) return;
  try {
    const stamp = new Date().toISOString().replace(/[-:]/g, "").slice(0, 15);
    // the source's own frame times (and names): a gap in the recording stays a gap; the rate
    // only paces the sending
    const frames = await api(`/api/sessions/${src}/frames`);
    const created = await api("/api/sessions", {
      method: "POST", headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ name: `live-${source.name}-${stamp}`, sensor: source.sensor }),
    });
    // the live pipeline runs the params of the source's newest batch run (what its viewer shows first)
    const shownRun = source.latest_run_id || source.last_run_id;
    if (shownRun) {
      const run = await api(`/api/runs/${shownRun}`);
      await api(`/api/sessions/${created.id}/live`, {
        method: "PUT", headers: { "Content-Type": "application/json" },
        body: JSON.stringify({ params: run.params }),
      });
    }
    state.live = {
      source: src, target: created.id, next: 0, total: frames.count, times: frames.times, names: frames.names || [],
      timer: null, busy: false, sent: 0, stopped: null,
    };
    $("#live-start").disabled = true;
    $("#live-stop").disabled = false;
    await refreshSessions();
    const tick = async () => {
      const live = state.live;
      if (!live || live.busy || live.stopped) return;
      if (live.next >= live.total) { stopLive("stream finished"); return; }
      live.busy = true;
      try {
        const i = live.next;
        const png = await (await api(`/api/sessions/${live.source}/frames/${i}`)).blob();
        if (live.stopped) return; // stopped while the frame was read: not sent
        const query = new URLSearchParams({ t: String(live.times[i]), name: live.names[i] || `${i}.png` });
        await api(`/api/sessions/${live.target}/frames?${query}`, {
          method: "POST", headers: { "Content-Type": "image/png" }, body: png,
        });
        live.next += 1;
        live.sent += 1;
        if (live.stopped) return; // stopped while the frame was sent: the final count says so
        status.textContent = `Streaming to session ${live.target}: ${live.sent}/${live.total} frames`;
        if (live.sent === 1) selectSession(live.target);
      } catch (e) {
        if (!live.stopped) stopLive(`stream stopped: ${e.message}`, true);
      } finally {
        live.busy = false;
        if (live.stopped) showStopped(live);
      }
    };
    // paced by a schedule, not setInterval: an interval tick that comes while a frame is still
    // in flight is skipped and never made up (4 Hz gave 2.4-3 frames/s); here each frame is
    // due 1/rate after the previous one's due time, sent at once if that has passed
    const period = 1000 / rate;
    let due = performance.now();
    const loop = async () => {
      const live = state.live;
      if (!live || live.stopped) return;
      await tick();
      if (state.live !== live || live.stopped) return;
      due += period;
      const now = performance.now();
      if (due < now - 1000) due = now; // far behind (a busy machine): no burst to catch up
      live.timer = setTimeout(loop, Math.max(0, due - now));
    };
    loop();
  } catch (e) {
    status.classList.add("err");
    status.textContent = `Could not start: ${e.message}`;
  }
}

// Stop the stream. A frame in flight (read or being posted) finishes first; the status line then
// gives the final count (showStopped, from the tick), so nothing overwrites it afterwards.
function stopLive(msg = "stopped", isError = false) {
  const live = state.live;
  if (live && live.timer) clearTimeout(live.timer);
  state.live = null;
  $("#live-start").disabled = false;
  $("#live-stop").disabled = true;
  if (live) {
    live.stopped = { msg, isError };
    if (!live.busy) showStopped(live);
  } else {
    const status = $("#live-status");
    status.classList.toggle("err", isError);
    status.textContent = msg;
  }
  refreshSessions();
}

function showStopped(live) {
  const status = $("#live-status");
  status.classList.toggle("err", live.stopped.isError);
  status.textContent = `Session ${live.target}: ${live.stopped.msg} after ${live.sent} frames.`;
  endLiveRun(live.target);
}

// the stream is over: end its live run (its frames are processed first), so the session no
// longer shows as live
async function endLiveRun(sid) {
  try {
    const s = await api(`/api/sessions/${sid}`);
    if (s.live_run_id) await api(`/api/runs/${s.live_run_id}/cancel`, { method: "POST" });
  } catch (e) {
    console.warn(`ending the live run of session ${sid}: ${e.message}`);
  }
  refreshSessions();
}

$("#live-start").addEventListener("click", startLive);
$("#live-stop").addEventListener("click", () => stopLive());
$("#toggle-side").addEventListener("click", () => $("#side").classList.toggle("hidden"));

// ---- presenter mode and keys: the viewer (iframe) owns the state; this page hides its header
// and side panel while the viewer says presenter mode is on, and forwards Space / Escape / P
// pressed here (outside the iframe) to it
function toViewer(key) {
  const frame = $("#viewer");
  if (!frame || !frame.contentWindow) return;
  frame.contentWindow.postMessage({ echotrack: "key", key }, location.origin);
}
function showPresenter(on) {
  document.body.classList.toggle("presenter", on);
  $("#presenter-off").hidden = !on;
}
window.addEventListener("message", (ev) => {
  if (ev.origin !== location.origin || !ev.data || ev.data.echotrack !== "presenter") return;
  const frame = $("#viewer");
  if (!frame || ev.source !== frame.contentWindow) return;
  showPresenter(Boolean(ev.data.on));
});
$("#presenter-on").addEventListener("click", () => toViewer("p"));
$("#presenter-off").addEventListener("click", () => { toViewer("escape"); showPresenter(false); });
const PAGE_KEYS = { Space: "space", Escape: "escape", KeyP: "p" };
document.addEventListener("keydown", (ev) => {
  const key = PAGE_KEYS[ev.code];
  if (!key || ev.ctrlKey || ev.metaKey || ev.altKey || ev.repeat) return;
  if (key !== "escape" && ev.target.closest("input,textarea,select,button,a")) return;
  if (key === "space") ev.preventDefault();
  toViewer(key);
});

refreshHealth();
refreshSessions();
setInterval(refreshSessions, 3000);
setInterval(refreshHealth, 15000);
