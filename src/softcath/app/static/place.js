// Where an element is on the page, watched frame by frame. A banner that appears
// above the views (an E-stop, a lost mark, a slow camera) pushes them down while
// the operator aims: a click aimed before the push lands on another point of the
// image and would set a target where nobody pointed. A view refuses a click made
// while it moves or within SETTLE_MS after (about a human reaction time).

export const SETTLE_MS = 500;

export class PlaceWatch {
  constructor(el) {
    this.el = el;
    this.rect = null;
    this.movedAt = -Infinity;
  }

  // Note the element's place; called once an animation frame and before every check.
  tick(now = performance.now()) {
    const r = this.el.getBoundingClientRect();
    const p = this.rect;
    if (p && (r.left !== p.left || r.top !== p.top || r.width !== p.width || r.height !== p.height)) {
      this.movedAt = now;
    }
    this.rect = r;
  }

  // True when the element has stayed where it is (place and size) for SETTLE_MS.
  settled(now = performance.now()) {
    this.tick(now);
    return now - this.movedAt >= SETTLE_MS;
  }
}

// A click handler that runs only for a press and a release on a settled element;
// otherwise `refused` is called (the page says why).
export function steadyClick(el, watch, onClick, refused) {
  let pressSettled = false;
  el.addEventListener("pointerdown", () => { pressSettled = watch.settled(); });
  el.addEventListener("click", e => {
    const ok = pressSettled && watch.settled();
    pressSettled = false;
    if (ok) onClick(e);
    else refused(e);
  });
}
