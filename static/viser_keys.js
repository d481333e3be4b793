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
