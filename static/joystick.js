// Virtual joystick on Pointer Events (one pointer per stick, dead zone, proportional output),
// also driven by held keys (keyboard.js) for hands that cannot drag.

const DEAD_ZONE = 0.15; // of the stick radius: tremor around the centre does nothing
const AXIS_SNAP = 0.12; // an output axis this small is zeroed, so straight moves stay straight

/** Map a raw deflection (unit disc) to the output: radial dead zone, then linear, axis snap. */
export function shape(dx, dy) {
  const m = Math.hypot(dx, dy);
  if (m < DEAD_ZONE) return { x: 0, y: 0 };
  const clamped = Math.min(m, 1);
  const gain = (clamped - DEAD_ZONE) / (1 - DEAD_ZONE) / m;
  let x = dx * gain;
  let y = dy * gain;
  if (Math.abs(x) < AXIS_SNAP) x = 0;
  if (Math.abs(y) < AXIS_SNAP) y = 0;
  return { x, y };
}

export class Joystick {
  /**
   * @param {HTMLElement} el the stick zone (touch-action: none)
   * @param {(value: {x: number, y: number}, active: boolean) => void} onChange
   *   x right, y down, each -1..1; called on every move and once with zero on release
   * @param {() => boolean} mayStart asked on touch-down; false leaves the stick idle
   */
  constructor(el, onChange, mayStart) {
    this.el = el;
    this.knob = el.querySelector(".stick-knob");
    this.onChange = onChange;
    this.mayStart = mayStart;
    this.pointerId = null;
    this.keysHeld = false;
    this.value = { x: 0, y: 0 };
    el.addEventListener("pointerdown", (e) => this.down(e));
    el.addEventListener("pointermove", (e) => this.move(e));
    for (const kind of ["pointerup", "pointercancel", "lostpointercapture"]) {
      el.addEventListener(kind, (e) => {
        if (e.pointerId === this.pointerId) this.release();
      });
    }
    el.addEventListener("contextmenu", (e) => e.preventDefault()); // long press must not open a menu
  }

  get active() {
    return this.pointerId !== null || this.keysHeld;
  }

  down(e) {
    if (this.pointerId !== null) return; // a second finger on the same stick is ignored
    if (!this.keysHeld && !this.mayStart()) return;
    e.preventDefault();
    this.pointerId = e.pointerId;
    this.keysHeld = false; // the finger takes over from the keys
    try {
      this.el.setPointerCapture(e.pointerId);
    } catch {
      // synthetic pointers cannot always be captured; moves still arrive over the zone
    }
    this.el.classList.add("active");
    this.move(e);
  }

  move(e) {
    if (e.pointerId !== this.pointerId) return;
    const rect = this.el.getBoundingClientRect();
    const radius = Math.min(rect.width, rect.height) / 2;
    const dx = (e.clientX - (rect.left + rect.width / 2)) / radius;
    const dy = (e.clientY - (rect.top + rect.height / 2)) / radius;
    const m = Math.hypot(dx, dy);
    const k = m > 1 ? 1 / m : 1;
    this.placeKnob(dx * k * radius * 0.7, dy * k * radius * 0.7);
    this.value = shape(dx, dy);
    this.onChange(this.value, true);
  }

  /**
   * Held keys as a deflection (each axis -1, 0 or 1); zero lets go. A finger on the stick wins.
   * @returns {boolean} whether the stick now follows the keys (false: refused or a finger is down)
   */
  holdKeys(x, y) {
    if (this.pointerId !== null) return false;
    if (x === 0 && y === 0) {
      this.release();
      return false;
    }
    if (!this.keysHeld && !this.mayStart()) return false;
    this.keysHeld = true;
    this.el.classList.add("active");
    // Two keys at once (a diagonal) are no faster than one.
    const m = Math.hypot(x, y);
    this.value = { x: x / m, y: y / m };
    const radius = Math.min(this.el.clientWidth, this.el.clientHeight) / 2;
    this.placeKnob(this.value.x * radius * 0.7, this.value.y * radius * 0.7);
    this.onChange(this.value, true);
    return true;
  }

  /** Let go: zero output now (also used on page hide, disconnect and STOP). */
  release() {
    if (!this.active) return;
    const id = this.pointerId;
    this.pointerId = null;
    this.keysHeld = false;
    if (id !== null && this.el.hasPointerCapture?.(id)) this.el.releasePointerCapture(id);
    this.el.classList.remove("active");
    this.placeKnob(0, 0);
    this.value = { x: 0, y: 0 };
    this.onChange(this.value, false);
  }

  placeKnob(xPx, yPx) {
    // Callers move the knob to at most 70 % of the radius so it stays inside the zone.
    this.knob.style.transform = `translate(calc(-50% + ${xPx}px), calc(-50% + ${yPx}px))`;
  }
}
