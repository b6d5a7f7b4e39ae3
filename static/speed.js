// The joystick speed: three radio buttons, remembered on the phone. As a radio group they are one
// Tab stop and the arrow keys choose, so Tab takes a keyboard past them in one step.

const STORAGE_KEY = "wheelarm.speed";
const DEFAULT_SPEED = 0.5;

function loadSpeed() {
  try {
    return Number(localStorage.getItem(STORAGE_KEY)) || DEFAULT_SPEED;
  } catch {
    return DEFAULT_SPEED;
  }
}

function saveSpeed(speed) {
  try {
    localStorage.setItem(STORAGE_KEY, String(speed));
  } catch {
    // storage disabled: the choice lasts for this page only
  }
}

export class SpeedChoice {
  /** @param {HTMLElement} group the radiogroup; its buttons carry data-speed */
  constructor(group) {
    this.buttons = [...group.querySelectorAll("[data-speed]")];
    const stored = loadSpeed();
    // A value no button offers (an older page's) would leave the group without a Tab stop.
    const offered = this.buttons.some((btn) => Number(btn.dataset.speed) === stored);
    this.value = offered ? stored : DEFAULT_SPEED;
    for (const btn of this.buttons) {
      btn.addEventListener("click", () => this.choose(btn));
    }
    group.addEventListener("keydown", (e) => this.key(e));
    this.render();
  }

  choose(btn) {
    this.value = Number(btn.dataset.speed);
    saveSpeed(this.value);
    this.render();
  }

  /** Up and right go faster, down and left slower: the way the buttons stand in every layout. */
  key(e) {
    const step = { ArrowUp: -1, ArrowRight: -1, ArrowDown: 1, ArrowLeft: 1 }[e.key];
    if (step === undefined) return;
    e.preventDefault();
    const at = this.buttons.findIndex((btn) => Number(btn.dataset.speed) === this.value);
    const next = this.buttons[Math.max(0, Math.min(this.buttons.length - 1, at + step))];
    this.choose(next);
    next.focus();
  }

  render() {
    for (const btn of this.buttons) {
      const chosen = Number(btn.dataset.speed) === this.value;
      btn.setAttribute("aria-checked", String(chosen));
      btn.tabIndex = chosen ? 0 : -1;
    }
  }
}
