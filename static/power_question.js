// The question before switching the arm off: servos without power let the arm go limp and sink,
// so "off" takes a second, deliberate "yes". Switching on and STOP never ask.

export class PowerOffQuestion {
  /**
   * @param {HTMLElement} box the question (role="alertdialog"), over the picture so that the
   *   sticks and STOP stay where they are and usable
   * @param {HTMLButtonElement} yes
   * @param {HTMLButtonElement} no
   * @param {HTMLElement} opener where the focus goes back to when the question closes
   * @param {() => void} onYes
   */
  constructor(box, yes, no, opener, onYes) {
    this.box = box;
    this.no = no;
    this.opener = opener;
    yes.addEventListener("click", () => {
      this.close();
      onYes();
    });
    no.addEventListener("click", () => this.close());
  }

  get open() {
    return !this.box.hidden;
  }

  /** Show the question with the focus on "No": a stray Enter or switch press keeps the arm on. */
  ask() {
    this.box.hidden = false;
    this.no.focus();
  }

  close() {
    if (!this.open) return;
    const hadFocus = this.box.contains(document.activeElement);
    this.box.hidden = true;
    if (hadFocus) this.opener.focus();
  }
}
