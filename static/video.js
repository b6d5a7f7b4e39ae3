// Live view: draws WebSocket JPEG frames letterboxed on a canvas and maps touches to frame pixels.

const STALE_AFTER_MS = 1000;
export const MAX_ZOOM = 3;

export class LiveView {
  /**
   * @param {HTMLCanvasElement} canvas the element showing the frame (exactly the image area)
   * @param {HTMLElement} box the area the image is fitted into
   * @param {HTMLElement} label frame number / age label
   * @param {HTMLElement} noImage the "no image" notice
   * @param {HTMLElement} noImageWhy why, in its live region (said once, when it changes)
   * @param {HTMLElement} noImageAge since when: outside the live region, as it ticks each second
   */
  constructor(canvas, box, label, noImage, noImageWhy, noImageAge) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.box = box;
    this.label = label;
    this.noImage = noImage;
    this.noImageWhy = noImageWhy;
    this.noImageAge = noImageAge;
    this.bitmap = null;
    this.seq = null; // seq of the frame on screen, the one a touch refers to
    this.lastFrameMs = null;
    this.pending = null; // newest undecoded frame; older ones are dropped
    this.decoding = false;
    this.marker = null;
    this.highlight = null; // the button a scan offers now: {x, y, r} in frame pixels
    // The part of the frame on screen: zoom factor and its top-left corner (frame pixels).
    this.zoom = 1;
    this.x0 = 0;
    this.y0 = 0;
    this.onZoom = () => {};
    this.offline = "connecting…";
    this.linkUp = false; // a frame is only live while the socket that brought it is up
    new ResizeObserver(() => this.fit()).observe(box);
    setInterval(() => this.checkLive(), 200);
    this.fit();
    this.checkLive();
  }

  /** Queue a received frame; only the newest one is decoded and drawn. */
  showFrame(seq, jpeg) {
    this.pending = { seq, jpeg };
    if (!this.decoding) this.decodeNext();
  }

  async decodeNext() {
    this.decoding = true;
    while (this.pending) {
      const { seq, jpeg } = this.pending;
      this.pending = null;
      let bitmap;
      try {
        bitmap = await createImageBitmap(new Blob([jpeg], { type: "image/jpeg" }));
      } catch {
        continue; // a corrupt frame is skipped; the next one replaces it
      }
      this.bitmap?.close();
      this.bitmap = bitmap;
      this.seq = seq;
      this.lastFrameMs = performance.now();
      if (this.canvas.width !== bitmap.width || this.canvas.height !== bitmap.height) {
        this.canvas.width = bitmap.width;
        this.canvas.height = bitmap.height;
        this.fit();
        this.setZoom(1);
      }
      this.draw();
      this.canvas.dataset.frameSeq = String(seq);
      this.checkLive();
    }
    this.decoding = false;
  }

  /** Frame size announced by the server, so the layout is right before the first frame. */
  setFrameSize(width, height) {
    if (!(width > 0 && height > 0) || this.bitmap) return;
    this.canvas.width = width;
    this.canvas.height = height;
    this.fit();
  }

  /** Size the canvas box to the largest rectangle of the frame's aspect inside the view. */
  fit() {
    const w = this.box.clientWidth;
    const h = this.box.clientHeight;
    if (w === 0 || h === 0) return;
    const scale = Math.min(w / this.canvas.width, h / this.canvas.height);
    const cssW = Math.floor(this.canvas.width * scale);
    const cssH = Math.floor(this.canvas.height * scale);
    const left = Math.floor((w - cssW) / 2);
    const top = Math.floor((h - cssH) / 2);
    Object.assign(this.canvas.style, {
      width: `${cssW}px`,
      height: `${cssH}px`,
      left: `${left}px`,
      top: `${top}px`,
    });
    // The frame number sits on the picture itself, not on the letterbox bars.
    this.label.style.left = `${left + 6}px`;
    this.label.style.top = `${top + 6}px`;
  }

  /** Frame pixel under a client point, or null outside the image, at the current zoom. */
  pixelAt(clientX, clientY) {
    const rect = this.canvas.getBoundingClientRect();
    const fx = (clientX - rect.left) / rect.width;
    const fy = (clientY - rect.top) / rect.height;
    if (fx < 0 || fx > 1 || fy < 0 || fy > 1) return null;
    return {
      x: Math.min(this.x0 + (fx * this.canvas.width) / this.zoom, this.canvas.width - 1),
      y: Math.min(this.y0 + (fy * this.canvas.height) / this.zoom, this.canvas.height - 1),
    };
  }

  /** How many frame pixels one CSS pixel of the picture covers now. */
  imagePxPerCssPx() {
    const width = this.canvas.getBoundingClientRect().width;
    return width > 0 ? this.canvas.width / this.zoom / width : 1;
  }

  /** The frame pixel at the middle of the picture on screen. */
  centre() {
    const w = this.canvas.width / this.zoom;
    const h = this.canvas.height / this.zoom;
    return { x: this.x0 + w / 2, y: this.y0 + h / 2 };
  }

  /** Enlarge the picture ``zoom`` times (1..MAX_ZOOM) around frame pixel ``at``. */
  setZoom(zoom, at = this.centre()) {
    this.zoom = Math.min(Math.max(zoom, 1), MAX_ZOOM);
    const w = this.canvas.width / this.zoom;
    const h = this.canvas.height / this.zoom;
    this.moveTo(at.x - w / 2, at.y - h / 2);
  }

  /** Move the enlarged picture with a finger's drag (CSS pixels). */
  panBy(dxCss, dyCss) {
    const k = this.imagePxPerCssPx();
    this.moveTo(this.x0 - dxCss * k, this.y0 - dyCss * k);
  }

  /** Put the window's top-left corner at frame pixel (x0, y0), kept inside the frame. */
  moveTo(x0, y0) {
    const w = this.canvas.width;
    const h = this.canvas.height;
    this.x0 = Math.min(Math.max(x0, 0), w - w / this.zoom);
    this.y0 = Math.min(Math.max(y0, 0), h - h / this.zoom);
    const r = (v) => Math.round(v * 10) / 10;
    // Test hook: the zoom and the window's top-left corner, in frame pixels.
    this.canvas.dataset.zoom = `${r(this.zoom)} ${r(this.x0)} ${r(this.y0)}`;
    this.draw();
    this.onZoom(this.zoom);
  }

  /** A copy of the frame on screen now, unzoomed: what a close-up of a choice is cut from. */
  snapshot() {
    if (!this.bitmap) return null;
    const copy = document.createElement("canvas");
    copy.width = this.bitmap.width;
    copy.height = this.bitmap.height;
    copy.getContext("2d").drawImage(this.bitmap, 0, 0);
    return copy;
  }

  /** Ring the button a scan offers ({x, y, r} in frame pixels), or none. */
  setHighlight(highlight) {
    this.highlight = highlight;
    // Test hook: the offered button's centre in frame pixels, empty without one.
    this.canvas.dataset.highlight = highlight ? `${highlight.x} ${highlight.y}` : "";
    this.draw();
  }

  /** Mark a chosen point (frame pixels); kind "pending" (asked) or "preview" (server's answer). */
  setMarker(marker) {
    this.marker = marker;
    // Test hook: what the marker shows, in frame pixels.
    this.canvas.dataset.marker = marker ? `${marker.kind} ${marker.x} ${marker.y}` : "";
    this.draw();
  }

  /** The socket is up: frames may come; ``reason`` is shown while they do not. */
  setOnline(reason) {
    this.linkUp = true;
    this.offline = reason;
    this.checkLive();
  }

  /** The socket is down: the picture is no longer live, at once. */
  setOffline(reason) {
    this.linkUp = false;
    this.offline = reason;
    this.checkLive();
  }

  get live() {
    const recent = this.lastFrameMs !== null && performance.now() - this.lastFrameMs < STALE_AFTER_MS;
    return this.linkUp && recent;
  }

  checkLive() {
    const live = this.live;
    this.canvas.dataset.live = String(live);
    this.canvas.classList.toggle("stale", !live);
    this.noImage.hidden = live;
    if (!live) {
      const age = this.lastFrameMs === null ? null : (performance.now() - this.lastFrameMs) / 1000;
      const since = age === null ? "" : `Last picture ${age.toFixed(0)} s ago`;
      if (this.noImageWhy.textContent !== this.offline) this.noImageWhy.textContent = this.offline;
      if (this.noImageAge.textContent !== since) this.noImageAge.textContent = since;
    }
    const zoomed = this.zoom > 1 ? ` · ${Math.round(this.zoom * 10) / 10}×` : "";
    this.label.textContent = this.seq === null ? "" : `#${this.seq}${live ? " · live" : ""}${zoomed}`;
  }

  draw() {
    const ctx = this.ctx;
    const w = this.canvas.width;
    const h = this.canvas.height;
    if (this.bitmap) {
      ctx.drawImage(this.bitmap, this.x0, this.y0, w / this.zoom, h / this.zoom, 0, 0, w, h);
    } else {
      ctx.fillStyle = "#111";
      ctx.fillRect(0, 0, w, h);
    }
    if (this.highlight) this.drawHighlight(this.highlight);
    if (this.marker) this.drawMarker(this.marker);
  }

  /** Canvas point of frame pixel (x, y) at the current zoom. */
  onCanvas(x, y) {
    return [(x - this.x0) * this.zoom, (y - this.y0) * this.zoom];
  }

  drawHighlight({ x, y, r }) {
    const ctx = this.ctx;
    const [cx, cy] = this.onCanvas(x, y);
    const radius = Math.max(r * this.zoom * 1.5, 16);
    ctx.save();
    // Thick, dark-edged and white like the focus ring: the scan's "this one?" stands out.
    for (const [style, width] of [["rgba(0,0,0,0.9)", 12], ["#fff", 6]]) {
      ctx.strokeStyle = style;
      ctx.lineWidth = width;
      ctx.beginPath();
      ctx.arc(cx, cy, radius, 0, 2 * Math.PI);
      ctx.stroke();
    }
    ctx.restore();
  }

  drawMarker({ x, y, kind }) {
    const ctx = this.ctx;
    const r = Math.max(14, this.canvas.width / 28);
    [x, y] = this.onCanvas(x, y);
    ctx.save();
    ctx.lineWidth = Math.max(3, this.canvas.width / 200);
    // A dark halo under a bright ring stays visible on any background.
    for (const [style, extra] of [["rgba(0,0,0,0.8)", 3], [kind === "preview" ? "#00e5ff" : "#ffd400", 0]]) {
      ctx.strokeStyle = style;
      ctx.lineWidth += extra;
      ctx.setLineDash(kind === "preview" ? [] : [6, 6]);
      ctx.beginPath();
      ctx.arc(x, y, r, 0, 2 * Math.PI);
      ctx.moveTo(x - r * 1.6, y);
      ctx.lineTo(x - r * 0.5, y);
      ctx.moveTo(x + r * 0.5, y);
      ctx.lineTo(x + r * 1.6, y);
      ctx.moveTo(x, y - r * 1.6);
      ctx.lineTo(x, y - r * 0.5);
      ctx.moveTo(x, y + r * 0.5);
      ctx.lineTo(x, y + r * 1.6);
      ctx.stroke();
      ctx.lineWidth -= extra;
    }
    ctx.restore();
  }
}
