// The close-up while the press card asks: the chosen button, enlarged from the very frame the
// user saw, so a shaky choice can be checked before the arm moves.

const MIN_SIDE_PX = 48; // frame pixels the close-up shows at least, for a tiny button
const BUTTONS_ACROSS = 2.4; // the button and a margin of its surroundings, to tell it apart

export class CloseUp {
  /** @param {HTMLCanvasElement} canvas the close-up (role="img", drawn at its own resolution) */
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
  }

  /**
   * Draw frame pixel (x, y) of ``frame`` (a canvas copy) enlarged, with a ring of ``radiusPx``,
   * in the bottom corner on the ``left`` or not; no frame, no close-up.
   */
  show(frame, x, y, radiusPx, left) {
    this.canvas.hidden = !frame;
    if (!frame) return;
    this.canvas.classList.toggle("left", left);
    this.canvas.classList.toggle("right", !left);
    const side = Math.max(MIN_SIDE_PX, 2 * BUTTONS_ACROSS * radiusPx);
    const w = this.canvas.width;
    const h = this.canvas.height;
    const ctx = this.ctx;
    ctx.fillStyle = "#000";
    ctx.fillRect(0, 0, w, h);
    ctx.imageSmoothingQuality = "high";
    ctx.drawImage(frame, x - side / 2, y - side / 2, side, side, 0, 0, w, h);
    const ring = (radiusPx / side) * w * 1.25;
    for (const [style, width] of [["rgba(0,0,0,0.8)", 7], ["#00e5ff", 3]]) {
      ctx.strokeStyle = style;
      ctx.lineWidth = width;
      ctx.beginPath();
      ctx.arc(w / 2, h / 2, ring, 0, 2 * Math.PI);
      ctx.stroke();
    }
    // Test hook: the frame pixel at the close-up's centre and the frame pixels it spans.
    this.canvas.dataset.centre = `${x} ${y} ${Math.round(side)}`;
  }

  clear() {
    this.canvas.hidden = true;
    this.canvas.dataset.centre = "";
  }
}
