// Short notices (why a touch did nothing, what the arm refused) shown inside the status box,
// where no control is, for long enough to read; a screen reader says them at once.

const NOTICE_MS = 6000;

export class Notice {
  /**
   * @param {HTMLElement} el the notice line (role="alert"; empty when there is nothing to say)
   * @param {HTMLElement} box the status box, marked while a notice stands in for its facts
   */
  constructor(el, box) {
    this.el = el;
    this.box = box;
    this.timer = null;
  }

  show(text) {
    clearTimeout(this.timer);
    // The same words twice in a row are said again: a live region only speaks on a change.
    if (this.el.textContent === text) this.el.textContent = "";
    this.el.textContent = text;
    this.box.classList.add("noticing");
    this.timer = setTimeout(() => this.clear(), NOTICE_MS);
  }

  clear() {
    clearTimeout(this.timer);
    this.el.textContent = "";
    this.box.classList.remove("noticing");
  }
}
