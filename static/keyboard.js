// Jogging from keys: keyboards, and the switch interfaces and head arrays that type keys. A held
// key is a stick held fully over; letting go, or the focus moving anywhere, stops at once, as
// lifting a finger does.

/** Key → [stick, x, y]: the same axes as dragging that stick that way (x right, y down). */
export const JOG_KEYS = {
  ArrowLeft: ["translate", -1, 0],
  ArrowRight: ["translate", 1, 0],
  ArrowUp: ["translate", 0, -1],
  ArrowDown: ["translate", 0, 1],
  PageUp: ["rotate", 0, -1], // closer
  w: ["rotate", 0, -1],
  PageDown: ["rotate", 0, 1], // away
  s: ["rotate", 0, 1],
  q: ["rotate", -1, 0], // turn left
  e: ["rotate", 1, 0], // turn right
};

/** The JOG_KEYS name of a key event, else null (letters in either case; no shortcuts). */
export function jogKey(event) {
  if (event.ctrlKey || event.altKey || event.metaKey) return null;
  const key = event.key.length === 1 ? event.key.toLowerCase() : event.key;
  return Object.hasOwn(JOG_KEYS, key) ? key : null;
}

/** @typedef {import("./joystick.js").Joystick} Joystick */

export class KeyJog {
  /**
   * @param {{translate: Joystick, rotate: Joystick}} sticks
   * @param {(target: EventTarget) => boolean} keysJogAt whether keys pressed with the focus on
   *   ``target`` jog (a text field or a radio group has its own use for them)
   */
  constructor(sticks, keysJogAt) {
    this.sticks = sticks;
    this.keysJogAt = keysJogAt;
    this.held = new Set();
    document.addEventListener("keydown", (e) => this.down(e));
    document.addEventListener("keyup", (e) => this.up(e));
    // Focus moving (Tab, a click elsewhere, a dialog) ends the hold: its key-up may never come.
    document.addEventListener("focusin", () => this.releaseAll());
    window.addEventListener("blur", () => this.releaseAll());
  }

  down(e) {
    const key = jogKey(e);
    if (key === null || !this.keysJogAt(e.target)) return;
    e.preventDefault(); // no scrolling, no typing
    if (e.repeat || this.held.has(key)) return; // auto-repeat: the jog stream already repeats
    this.held.add(key);
    this.apply(JOG_KEYS[key][0]);
  }

  up(e) {
    const key = jogKey(e);
    if (key === null || !this.held.delete(key)) return;
    e.preventDefault();
    this.apply(JOG_KEYS[key][0]);
  }

  /** Give one stick the sum of its held keys. */
  apply(stick) {
    let x = 0;
    let y = 0;
    for (const key of this.held) {
      const [name, kx, ky] = JOG_KEYS[key];
      if (name === stick) {
        x += kx;
        y += ky;
      }
    }
    const taken = this.sticks[stick].holdKeys(x, y);
    // Refused (view only, arm off, a press running, a finger on the stick): forget those keys,
    // or letting go of another one later would start the stick moving unasked.
    if (!taken && (x !== 0 || y !== 0)) {
      for (const key of [...this.held]) {
        if (JOG_KEYS[key][0] === stick) this.held.delete(key);
      }
    }
  }

  /** Forget the held keys without touching the sticks (their owner released them already). */
  forget() {
    this.held.clear();
  }

  releaseAll() {
    if (this.held.size === 0) return;
    this.held.clear();
    this.sticks.translate.holdKeys(0, 0);
    this.sticks.rotate.holdKeys(0, 0);
  }
}
