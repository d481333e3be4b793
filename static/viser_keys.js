// EchoTrack: keep viser 1.1.1's keyboard camera off the GUI's widgets.
//
// The viser client moves the camera on ArrowLeft/Right/Up/Down and W A S D Q E, from keydown
// listeners on `document`, unless the focus is in an <input>, <select> or <textarea>. A
// slider thumb is a <div role="slider">, so ArrowRight on a focused slider moved the slider
// one step *and* turned the map. This listener is registered before the client's (this
// script runs first, in <head>) and stops a camera key whose target is a GUI widget. React
// has already handled the key at its root element below `document`, so the widget still
// gets it; only the camera does not. Other keys (Escape, Enter, Tab, ...) pass untouched.
(function () {
  "use strict";
  var CAMERA_KEYS = {
    ArrowLeft: 1, ArrowRight: 1, ArrowUp: 1, ArrowDown: 1,
    KeyW: 1, KeyA: 1, KeyS: 1, KeyD: 1, KeyQ: 1, KeyE: 1,
  };
  var WIDGETS =
    '[role="slider"],[role="tab"],[role="radio"],[role="radiogroup"],[role="switch"],' +
    '[role="checkbox"],[role="combobox"],[role="listbox"],[role="option"],[role="menuitem"],' +
    'button,a[href]';
  document.addEventListener("keydown", function (ev) {
    var t = ev.target;
    if (CAMERA_KEYS[ev.code] && t instanceof Element && t.closest(WIDGETS)) {
      ev.stopImmediatePropagation();
    }
  });
})();
