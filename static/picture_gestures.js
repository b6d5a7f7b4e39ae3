// Touches on the picture: a tap chooses, a double tap zooms there (or back), a drag moves the
// enlarged picture, two fingers pinch the zoom.

const TAP_SLOP_PX = 24; // a touch that wanders less than this is a tap, not a drag
const TAP_MAX_MS = 2000;
const DOUBLE_TAP_MS = 350;
const DOUBLE_TAP_SLOP_PX = 40; // a shaking hand's second tap lands near, not on, the first

/** @typedef {import("./video.js").LiveView} LiveView */

export class PictureGestures {
  /**
   * @param {LiveView} view the picture
   * @param {{tap: (x: number, y: number) => void, doubleTap: (x: number, y: number) => void}}
   *   on what a tap and a double tap at a client point do
   */
  constructor(view, on) {
    this.view = view;
    this.on = on;
    this.fingers = new Map(); // pointerId → {x, y}, every pointer down on the picture
    this.down = null; // the one-finger gesture: {id, x, y, t, panned}
    this.pinch = null; // {distance, zoom}: the two-finger gesture's start
    this.lastTap = null; // {x, y, t}: the last tap, the first half of a double tap
    const canvas = view.canvas;
    canvas.addEventListener("pointerdown", (e) => this.start(e));
    canvas.addEventListener("pointermove", (e) => this.move(e));
    canvas.addEventListener("pointerup", (e) => this.end(e, true));
    canvas.addEventListener("pointercancel", (e) => this.end(e, false));
    canvas.addEventListener("contextmenu", (e) => e.preventDefault());
    // Two taps on the picture with a touch elsewhere between them (a control, the status) are
    // two choices, however quick: only taps in a row make a double tap.
    document.addEventListener(
      "pointerdown",
      (e) => {
        if (e.target !== canvas) this.lastTap = null;
      },
      true,
    );
  }

  start(e) {
    this.fingers.set(e.pointerId, { x: e.clientX, y: e.clientY });
    if (this.fingers.size === 1 && e.isPrimary) {
      this.down = { id: e.pointerId, x: e.clientX, y: e.clientY, t: performance.now(), panned: false };
    } else if (this.fingers.size === 2) {
      this.down = null; // two fingers make no tap
      this.pinch = { distance: this.spread(), zoom: this.view.zoom };
    }
  }

  move(e) {
    const was = this.fingers.get(e.pointerId);
    if (!was) return;
    const now = { x: e.clientX, y: e.clientY };
    this.fingers.set(e.pointerId, now);
    if (this.pinch && this.fingers.size === 2) {
      const [a, b] = [...this.fingers.values()];
      const middle = this.view.pixelAt((a.x + b.x) / 2, (a.y + b.y) / 2) ?? undefined;
      this.view.setZoom((this.pinch.zoom * this.spread()) / this.pinch.distance, middle);
      return;
    }
    const d = this.down;
    if (!d || d.id !== e.pointerId || this.view.zoom <= 1) return;
    if (!d.panned && Math.hypot(now.x - d.x, now.y - d.y) < TAP_SLOP_PX) return;
    d.panned = true;
    this.view.panBy(now.x - was.x, now.y - was.y);
  }

  end(e, lifted) {
    this.fingers.delete(e.pointerId);
    if (this.fingers.size < 2) this.pinch = null;
    const d = this.down;
    if (!d || d.id !== e.pointerId) return;
    this.down = null;
    const moved = Math.hypot(e.clientX - d.x, e.clientY - d.y);
    if (!lifted || d.panned || moved >= TAP_SLOP_PX || performance.now() - d.t >= TAP_MAX_MS) {
      return;
    }
    // The touch-down point is what the user aimed at; tremor moves the lift-off point.
    const last = this.lastTap;
    if (last && d.t - last.t < DOUBLE_TAP_MS && Math.hypot(d.x - last.x, d.y - last.y) < DOUBLE_TAP_SLOP_PX) {
      this.lastTap = null;
      this.on.doubleTap(last.x, last.y);
      return;
    }
    this.lastTap = { x: d.x, y: d.y, t: d.t };
    this.on.tap(d.x, d.y);
  }

  spread() {
    const [a, b] = [...this.fingers.values()];
    return Math.max(Math.hypot(a.x - b.x, a.y - b.y), 1);
  }
}
