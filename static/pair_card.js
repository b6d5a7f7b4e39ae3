// "Pair a phone": the QR Code wheelarm run printed, shown on this phone for a second one to
// scan (a carer's phone, a new phone), over the picture so that the sticks and STOP stay usable.

export class PairCard {
  /**
   * @param {HTMLElement} box the card (role="dialog"), over the picture
   * @param {HTMLImageElement} image the QR Code
   * @param {HTMLElement} text what to do, or why there is no code
   * @param {HTMLButtonElement} closeButton
   * @param {HTMLElement} opener where the focus goes back to when the card closes
   * @param {() => Promise<{status: number, body: any}>} fetchPairing GET /api/pairing
   */
  constructor(box, image, text, closeButton, opener, fetchPairing) {
    this.box = box;
    this.image = image;
    this.text = text;
    this.closeButton = closeButton;
    this.opener = opener;
    this.fetchPairing = fetchPairing;
    closeButton.addEventListener("click", () => this.close());
  }

  get open() {
    return !this.box.hidden;
  }

  async show() {
    this.image.hidden = true;
    this.text.textContent = "Getting the code…";
    this.box.hidden = false;
    this.closeButton.focus();
    let answer;
    try {
      answer = await this.fetchPairing();
    } catch {
      answer = { status: 0, body: null };
    }
    if (!this.open) return;
    const body = answer.body;
    if (answer.status === 200 && typeof body?.qr === "string" && body.qr.startsWith("data:image/")) {
      // A data URI in an <img>: an image, never markup that could run.
      this.image.src = body.qr;
      this.image.hidden = false;
      this.text.textContent =
        "Scan it with the other phone's camera. Whoever has this code can move the arm.";
    } else {
      const why = typeof body?.error === "string" ? body.error : "the arm did not answer";
      this.text.textContent = `No code to show: ${why}.`;
    }
  }

  close() {
    if (!this.open) return;
    const hadFocus = this.box.contains(document.activeElement);
    this.box.hidden = true;
    this.image.removeAttribute("src");
    if (hadFocus) this.opener.focus();
  }
}
