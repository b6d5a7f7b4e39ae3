// Scanning for switch users: the buttons the vision finds are offered one after another, each
// for a dwell time the user sets; one switch press (Space or Enter) takes the one on offer.

const DWELL_KEY = "wheelarm.scanDwellS";
export const DWELL_CHOICES_S = [0.75, 1, 1.5, 2, 3, 5];
const DEFAULT_DWELL_S = 1.5;

/** The dwell stored on this phone, else the default; only one of the offered choices. */
export function storedDwellS() {
  const value = Number(localStorage.getItem(DWELL_KEY));
  return DWELL_CHOICES_S.includes(value) ? value : DEFAULT_DWELL_S;
}

export class Scanning {
  /**
   * @param {{
   *   list: () => Promise<{buttons: {x: number, y: number, radius_px: number, name?: string}[],
   *     frame_seq: number, frame: HTMLCanvasElement | null} | null>,
   *   offer: (button: {x: number, y: number, radius_px: number} | null) => void,
   *   say: (text: string) => void,
   *   changed: () => void,
   * }} hooks list fetches the buttons (null: it failed and said why); offer shows the button
   *   on offer (null: none); say puts words in the live region; changed: active or paused changed
   */
  constructor(hooks) {
    this.hooks = hooks;
    this.active = false;
    this.paused = false; // a choice is open: the offer holds still
    this.buttons = [];
    this.source = null; // {seq, frame}: the picture the buttons were found in
    this.index = 0;
    this.timer = null;
    this.dwellS = storedDwellS();
  }

  get current() {
    return this.active && this.buttons.length ? this.buttons[this.index] : null;
  }

  async start() {
    this.active = true;
    this.paused = false;
    this.hooks.changed();
    this.hooks.say("Looking for buttons in the picture…");
    const listed = await this.hooks.list();
    if (!this.active) return; // stopped while asking
    if (!listed || listed.buttons.length === 0) {
      this.stop(listed ? "No buttons found in the picture: bring them into view first." : "");
      return;
    }
    this.buttons = listed.buttons;
    this.source = { seq: listed.frame_seq, frame: listed.frame };
    this.index = 0;
    this.show();
    this.run();
  }

  stop(words = "") {
    clearInterval(this.timer);
    this.timer = null;
    const was = this.active;
    this.active = false;
    this.paused = false;
    this.buttons = [];
    this.hooks.offer(null);
    this.hooks.say(words);
    if (was) this.hooks.changed();
  }

  /** Hold the offer still: the button on offer is being chosen. */
  pause() {
    clearInterval(this.timer);
    this.timer = null;
    this.paused = true;
    this.hooks.offer(null);
    this.hooks.changed();
  }

  /** The choice was put aside: offer the next button. */
  resume() {
    if (!this.active || !this.paused) return;
    this.paused = false;
    this.step();
    this.run();
    this.hooks.changed();
  }

  setDwell(seconds) {
    if (!DWELL_CHOICES_S.includes(seconds)) return;
    this.dwellS = seconds;
    localStorage.setItem(DWELL_KEY, String(seconds));
    if (this.timer !== null) this.run();
  }

  run() {
    clearInterval(this.timer);
    this.timer = setInterval(() => this.step(), this.dwellS * 1000);
  }

  step() {
    this.index = (this.index + 1) % this.buttons.length;
    this.show();
  }

  show() {
    const n = this.buttons.length;
    const button = this.buttons[this.index];
    this.hooks.offer(button);
    this.hooks.say(`${offerWords(button, this.index, n)}: Space or Enter chooses it.`);
  }
}

/**
 * The button on offer, by the name the server gives it (its place among the buttons found, as
 * the done message names it), with the count to tell how far the scan has come.
 */
export function offerWords(button, index, n) {
  const count = `${index + 1} of ${n}`;
  return button.name ? `The button ${button.name} (${count})` : `Button ${count}`;
}
