// The on-screen thumb-stick (pointer and touch): a square pad giving
// -512..+512 on each axis like the paper's analog stick (section 5.2).
// It springs back to centre when released, as a real thumb-stick does.

export const FULL = 512;
// How far the knob's centre travels from the pad's centre at full scale, in % of
// the pad: the knob is 22 % wide (style.css), so 50 - 11 keeps it inside the pad.
const TRAVEL = 39;

export class StickPad {
  constructor(el, knob, ghost, onMove) {
    this.el = el;
    this.knob = knob;
    this.ghost = ghost;
    this.onMove = onMove;
    this.value = [0, 0];
    this.active = false;
    this._pointer = null;
    this._rect = null;
    el.addEventListener("pointerdown", e => {
      if (this._pointer !== null) return;
      this._pointer = e.pointerId;
      // The pad's place when pressed holds for the whole drag: a banner that pushes
      // the page down under a held finger must not make the stick jump.
      this._rect = el.getBoundingClientRect();
      el.setPointerCapture(e.pointerId);
      this.active = true;
      el.classList.add("active");
      this._fromEvent(e);
      e.preventDefault();
    });
    // pointerrawupdate (Chromium, secure contexts such as 127.0.0.1) is dispatched
    // as soon as the input arrives; pointermove waits for the next animation
    // frame, up to 16 ms later. The stick takes the earlier one where it exists.
    const moveEvent = "onpointerrawupdate" in window ? "pointerrawupdate" : "pointermove";
    el.addEventListener(moveEvent, e => {
      if (e.pointerId !== this._pointer) return;
      this._fromEvent(e);
    });
    const end = e => {
      if (e.pointerId !== this._pointer) return;
      this._pointer = null;
      this._rect = null;
      this.active = false;
      el.classList.remove("active");
      this.set(0, 0, e.timeStamp);
    };
    el.addEventListener("pointerup", end);
    el.addEventListener("pointercancel", end);
    el.addEventListener("lostpointercapture", end);
  }

  _fromEvent(e) {
    const r = this._rect || this.el.getBoundingClientRect();
    const nx = ((e.clientX - r.left) / r.width) * 2 - 1;
    const ny = 1 - ((e.clientY - r.top) / r.height) * 2;
    // Full scale where the knob's centre stops (TRAVEL): the knob stays under the finger.
    const k = 50 / TRAVEL;
    this.set(Math.round(Math.max(-1, Math.min(1, nx * k)) * FULL),
             Math.round(Math.max(-1, Math.min(1, ny * k)) * FULL), e.timeStamp);
  }

  set(x, y, timeStamp) {
    this.value = [x, y];
    this._place(this.knob, x, y);
    this.onMove(x, y, timeStamp);
  }

  // Show where the loop's stick actually is (another input or another page may move it).
  showServer(x, y) { this._place(this.ghost, x, y); }

  _place(node, x, y) {
    const fx = 50 + (x / FULL) * TRAVEL, fy = 50 - (y / FULL) * TRAVEL;
    node.style.left = fx + "%";
    node.style.top = fy + "%";
  }
}
