// EchoTrack: keep viser 1.1.1's keyboard camera off the arrow keys of the GUI's widgets.
//
// The viser client turns the camera on ArrowLeft/Right/Up/Down (and moves it on W A S D Q E),
// from keydown listeners on `document`, unless the focus is in an <input>, <select> or
// <textarea>. A slider thumb is a <div role="slider">, so ArrowRight on a focused slider moved
// the slider one step *and* turned the map. This listener is registered before the client's
// (this script runs first, in <head>) and stops an arrow key whose target is a widget that
// uses the arrows itself (slider, tabs, radio group, list, menu). React has already handled
// the key at its root element below `document`, so the widget still gets it; only the camera
// does not. Every other key, and the arrows on anything else (a button just clicked, the
// map), reach the camera as before.
(function () {
  "use strict";
  var ARROWS = { ArrowLeft: 1, ArrowRight: 1, ArrowUp: 1, ArrowDown: 1 };
  var ARROW_WIDGETS =
    '[role="slider"],[role="tab"],[role="tablist"],[role="radio"],[role="radiogroup"],' +
    '[role="listbox"],[role="option"],[role="menu"],[role="menuitem"],[role="combobox"]';
  document.addEventListener("keydown", function (ev) {
    var t = ev.target;
    if (ARROWS[ev.code] && t instanceof Element && t.closest(ARROW_WIDGETS)) {
      ev.stopImmediatePropagation();
    }
  });
})();

// EchoTrack: the keys the viser client has no use for, sent to this viewer's server side
// (POST /viser/s/{sid}/clients/{cid}/key; the server sets window.__echotrack on connect):
// Space plays / pauses, Escape leaves presenter mode, P toggles it. Not while typing in a
// field or with the focus on a control that uses the key itself (a button's Space clicks it).
(function () {
  "use strict";
  var KEYS = { Space: "space", Escape: "escape", KeyP: "p" };
  var OWN =
    'input,textarea,select,button,[contenteditable="true"],[role="slider"],[role="button"],' +
    '[role="checkbox"],[role="combobox"],[role="option"],[role="tab"],[role="menuitem"]';
  function send(key) {
    var me = window.__echotrack;
    if (!me) return false;
    fetch("/viser/s/" + me.sid + "/clients/" + me.client + "/key?key=" + key, { method: "POST" });
    return true;
  }
  window.__echotrackKey = send;
  document.addEventListener("keydown", function (ev) {
    var key = KEYS[ev.code];
    if (!key || ev.ctrlKey || ev.metaKey || ev.altKey || ev.repeat) return;
    var t = ev.target;
    if (key !== "escape" && t instanceof Element && t.closest(OWN)) return;
    if (send(key) && key === "space") ev.preventDefault();
  });
  // the landing page forwards the keys pressed while its own page has the focus
  window.addEventListener("message", function (ev) {
    if (ev.origin !== location.origin || !ev.data || ev.data.echotrack !== "key") return;
    send(String(ev.data.key));
  });
})();

// EchoTrack: the Metrics charts' current-frame marker and click-to-seek. The server sends each
// chart's time range (window.__echotrackPlots, by chart title) and the frame shown
// (window.__echotrackNow, s); a yellow line is drawn over each chart at that time, and a click
// on a chart asks the server to show the frame at that time (POST .../seek).
(function () {
  "use strict";
  window.__echotrackPlots = window.__echotrackPlots || {};
  window.__echotrackNow = window.__echotrackNow == null ? null : window.__echotrackNow;
  function charts() {
    var out = [];
    document.querySelectorAll(".uplot").forEach(function (u) {
      var title = u.querySelector(".u-title");
      var over = u.querySelector(".u-over");
      if (title && over) out.push({ title: title.textContent, over: over });
    });
    return out;
  }
  function draw() {
    charts().forEach(function (c) {
      var r = window.__echotrackPlots[c.title];
      var t = window.__echotrackNow;
      var m = c.over.querySelector(".echotrack-now");
      if (!r || t == null || !(r[1] > r[0])) {
        if (m) m.remove();
        return;
      }
      if (!m) {
        m = document.createElement("div");
        m.className = "echotrack-now";
        m.style.cssText = "position:absolute;top:0;bottom:0;width:2px;margin-left:-1px;background:#ffd400;pointer-events:none;";
        c.over.appendChild(m);
      }
      var f = Math.max(0, Math.min(1, (t - r[0]) / (r[1] - r[0])));
      m.style.left = (100 * f).toFixed(3) + "%";
      m.dataset.t = String(t);
    });
  }
  window.__echotrackDraw = draw;
  setInterval(draw, 500); // charts are re-created when their tab is opened again
  document.addEventListener("click", function (ev) {
    var over = ev.target instanceof Element ? ev.target.closest(".u-over") : null;
    var me = window.__echotrack;
    if (!over || !me) return;
    var u = over.closest(".uplot");
    var title = u ? u.querySelector(".u-title") : null;
    if (!title || !window.__echotrackPlots[title.textContent]) return;
    var b = over.getBoundingClientRect();
    var f = Math.max(0, Math.min(1, (ev.clientX - b.left) / b.width));
    fetch("/viser/s/" + me.sid + "/clients/" + me.client + "/seek?plot=" + encodeURIComponent(title.textContent) + "&fraction=" + f, { method: "POST" });
  }, true);
})();

// EchoTrack: an embedded viewer (the landing page's iframe) reconnects at once when the server
// moves it to another session (POST /viser/slots/{slot} closes its websocket). viser 1.1.1's
// client only retries a lost connection while `document.hasFocus()`, and an iframe has no focus
// after a click on the landing page's session list, so it would sit disconnected; embedded,
// it counts as focused (a stand-alone viewer tab keeps viser's behaviour).
(function () {
  "use strict";
  if (window.parent === window) return;
  document.hasFocus = function () { return true; };
})();
