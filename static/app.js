// The phone GUI: wires the live view, joysticks, keys, buttons and status to the wheelarm server.

import { CloseUp } from "./closeup.js";
import { Connection } from "./connection.js";
import { Joystick } from "./joystick.js";
import { KeyJog } from "./keyboard.js";
import { Notice } from "./notice.js";
import { forgetToken, storeToken, takeToken, tokenFromText } from "./pairing.js";
import { PictureGestures } from "./picture_gestures.js";
import { PairCard } from "./pair_card.js";
import { PowerOffQuestion } from "./power_question.js";
import { DWELL_CHOICES_S, Scanning } from "./scanning.js";
import { SpeedChoice } from "./speed.js";
import {
  READY_WORDS,
  SteadyWords,
  TASK_STATES,
  details,
  headline,
  headlineGroup,
  isPaced,
} from "./status.js";
import { LiveView, MAX_ZOOM } from "./video.js";

const JOG_PERIOD_MS = 50; // 20 Hz while a stick is held; the server deadman is 0.3 s
// A tap this near a button (CSS px on screen, whatever the zoom) chooses it: a shaking finger
// misses by that much. The server finds the button; on a bare wall it says so.
const REACH_CSS_PX = 32;
const BUTTON_RADIUS_PX = 17; // a button's radius in the picture until the server says (frame px)
const PREVIEW_WAIT_MS = 2000; // no answer by then: offer the raw tap point (a later answer still counts)
const POWER_WAIT_MS = 4000;
const STATUS_STALE_MS = 2000;
// After the arm said the press started, until its status shows the task: the status may still
// say how the last one ended (or "Ready"), which would flash between "Starting" and the task.
const STARTING_MS = 3000;
const ENDED_STATES = new Set(["done", "aborted", "stopped"]);
// What each action button asks the arm to do (docs/design.md §8.3): the names on the buttons.
const ACTION_FIELDS = {
  press: { action: "press" },
  hold: { action: "hold", hold_s: 4 },
  knock: { action: "knock", knocks: 3 },
};
const ALL_ACTIONS = ["press", "hold", "knock"];

const $ = (id) => document.getElementById(id);

/** Set text only when it changes: status arrives at 5 Hz and screen readers announce changes. */
function setText(el, text) {
  if (el.textContent !== text) el.textContent = text;
}

/** What identifies one ended press (or STOP) in the status, so a new choice can put it aside. */
function outcomeKey(status) {
  if (!status || !ENDED_STATES.has(status.state)) return null;
  return `${status.state} ${JSON.stringify(status.last_task ?? null)}`;
}

class Gui {
  constructor(token) {
    this.token = token;
    this.status = null;
    this.setupSaid = false;
    this.statusAtMs = 0;
    this.steady = new SteadyWords(); // the status words change only when the news does
    this.startedAtMs = null; // when the arm said a press started, until its status shows it
    this.clientId = null;
    this.clientKey = null; // names this page on REST requests, so they count as its own
    this.controllerId = null;
    this.controller = null; // null: not told yet
    this.preview = null; // {phase: "asking"|"shown"|"starting", x, y, tap, seq, snapped, answered}
    this.previewTimer = null;
    this.actionTimer = null; // while scanning: offers a choice's actions one after another
    this.actionOffer = null; // the confirm card's button on offer to the switch
    this.powerWanted = null;
    this.powerTimer = null;
    this.jogTimer = null;
    this.lastJogMs = 0;
    this.outcomeSetAside = null; // outcomeKey of the ended press a later choice put aside

    this.view = new LiveView(
      $("video"),
      $("view"),
      $("frame-label"),
      $("no-image"),
      $("no-image-why"),
      $("no-image-age"),
    );
    this.view.onZoom = (zoom) => this.renderZoom(zoom);
    this.closeUp = new CloseUp($("confirm-crop"));
    this.quietAnswers = 0; // answers still to come for choices a double tap took back
    this.scanning = new Scanning({
      list: () => this.listButtons(),
      offer: (button) => this.offer(button),
      say: (text) => setText($("scan-text"), text),
      changed: () => this.render(),
    });
    this.swallowSpaceUp = false; // a switch press taken by the scan: its key-up clicks nothing
    this.notice = new Notice($("notice"), $("status"));
    this.speed = new SpeedChoice($("speed"));
    this.pairCard = new PairCard(
      $("pair-card"),
      $("pair-qr"),
      $("pair-text"),
      $("pair-close"),
      $("pair"),
      () => this.fetchPairing(),
    );
    this.question = new PowerOffQuestion(
      $("power-off"),
      $("power-off-yes"),
      $("power-off-no"),
      $("power"),
      () => this.setPower(false),
    );
    this.translate = new Joystick(
      $("joystick-translate"),
      (_, active) => this.onStick(active),
      () => this.mayJog(),
    );
    this.rotate = new Joystick(
      $("joystick-rotate"),
      (_, active) => this.onStick(active),
      () => this.mayJog(),
    );
    this.keys = new KeyJog({ translate: this.translate, rotate: this.rotate }, (target) =>
      this.keysJogAt(target),
    );
    this.conn = new Connection({
      token,
      onMessage: (msg) => this.onMessage(msg),
      onFrame: (seq, jpeg) => this.view.showFrame(seq, jpeg),
      onState: (state) => this.onConnection(state),
      tokenRejected: () => this.tokenRejected(),
    });
    this.bindButtons();
    this.bindVideo();
    this.bindPageLifecycle();
    setInterval(() => this.render(), 500);
    this.render();
    this.conn.connect();
  }

  // server ------------------------------------------------------------------------------

  onMessage(msg) {
    switch (msg.type) {
      case "hello":
      case "control":
        this.clientId = msg.client_id ?? this.clientId;
        this.clientKey = msg.client_key ?? this.clientKey;
        this.controllerId = msg.controller_id ?? null;
        this.controller = Boolean(msg.controller);
        if (msg.width && msg.height) this.view.setFrameSize(msg.width, msg.height);
        if (!this.controller) {
          this.releaseSticks();
          this.scanning.stop();
        }
        break;
      case "status":
        this.status = msg;
        this.statusAtMs = performance.now();
        this.sayFirstSetup(msg);
        if (msg.you !== undefined) this.clientId = msg.you;
        if ("controller_id" in msg) {
          this.controllerId = msg.controller_id;
          if (this.clientId !== null) this.controller = msg.controller_id === this.clientId;
          if (this.controller === false) {
            this.releaseSticks();
            this.scanning.stop();
          }
        }
        if (TASK_STATES.has(msg.state)) this.scanning.stop(); // the scan found its button
        if (TASK_STATES.has(msg.state) || msg.state === "fault") this.startedAtMs = null;
        if (TASK_STATES.has(msg.state) && this.preview?.phase !== "asking") this.clearPreview();
        if (this.powerWanted !== null && msg.powered === this.powerWanted) {
          this.powerWanted = null;
          clearTimeout(this.powerTimer);
        }
        break;
      case "target_preview":
        // A slow answer still moves the marker while the choice is open, if it is for this tap.
        if (this.previewAnswers(msg)) {
          clearTimeout(this.previewTimer);
          const actions = Array.isArray(msg.actions) ? msg.actions : ALL_ACTIONS;
          this.showPreview(msg.x, msg.y, Boolean(msg.snapped), true, msg.button?.radius_px, actions);
        } else if (this.quietAnswers > 0) {
          this.quietAnswers -= 1;
        }
        break;
      case "target_started":
        this.scanning.stop();
        this.clearPreview();
        this.startedAtMs = performance.now();
        break;
      case "error":
        if (msg.command === "target" && this.quietAnswers > 0 && this.preview?.phase !== "starting") {
          this.quietAnswers -= 1; // the refusal of a tap that was half of a double tap
          break;
        }
        this.notify(msg.message || "The arm refused that command.");
        if (msg.command === "target") {
          this.clearPreview();
          this.scanning.resume(); // refused: offer the next one
        }
        if (msg.command === "power") this.powerWanted = null;
        if (msg.command === "jog") this.releaseSticks(); // refused: stop streaming, say it once
        break;
      default:
        break;
    }
    this.render();
  }

  onConnection(state) {
    if (state === "open") {
      this.view.setOnline("waiting for the camera");
    } else if (state === "rejected") {
      forgetToken();
      showPairing("This phone's pairing link was not accepted (the token changed?). " +
        "Scan the QR code again or open the new printed link.");
    } else {
      // The server deadman stops a jog anyway; releasing shows the user it has stopped.
      this.releaseSticks();
      this.scanning.stop();
      this.controller = null;
      this.view.setOffline(state === "connecting" ? "connecting…" : "not connected");
      if (this.preview) this.clearPreview();
    }
    this.render();
  }

  async tokenRejected() {
    try {
      const r = await fetch("/api/status", { headers: this.authHeaders(), cache: "no-store" });
      return r.status === 401;
    } catch {
      return false; // server unreachable: keep retrying
    }
  }

  authHeaders() {
    const headers = { Authorization: `Bearer ${this.token}`, "Content-Type": "application/json" };
    if (this.clientKey) headers["X-Wheelarm-Client"] = this.clientKey;
    return headers;
  }

  /** GET /api/pairing: the link and QR Code for another phone. */
  async fetchPairing() {
    const r = await fetch("/api/pairing", { headers: this.authHeaders(), cache: "no-store" });
    return { status: r.status, body: await r.json().catch(() => null) };
  }

  togglePairCard() {
    if (this.pairCard.open) {
      this.pairCard.close();
      return;
    }
    this.question.close(); // one card over the picture at a time
    this.pairCard.show();
  }

  /** POST to the REST API (STOP's second path, and the fallback when the socket is down). */
  async post(path, body, keepalive = false) {
    try {
      const r = await fetch(path, {
        method: "POST",
        headers: this.authHeaders(),
        body: JSON.stringify(body ?? {}),
        keepalive,
        cache: "no-store",
      });
      if (!r.ok) {
        const err = await r.json().catch(() => ({}));
        this.notify(err.error || `The arm refused (${r.status}).`);
      }
      return r.ok;
    } catch {
      return false;
    }
  }

  /** A command over the socket, else over HTTP; returns false when neither could be tried. */
  command(message, path, body) {
    if (this.conn.send(message)) return true;
    if (path) {
      this.post(path, body);
      return true;
    }
    this.notify("Not connected to the arm.");
    return false;
  }

  // buttons -----------------------------------------------------------------------------

  bindButtons() {
    const stop = $("stop");
    // pointerdown is the earliest event; click covers keyboards and switch access. STOP twice is harmless.
    stop.addEventListener("pointerdown", () => this.stop());
    stop.addEventListener("click", () => this.stop());
    // Space would click only on its release: STOP goes on the press, as its pointerdown does.
    stop.addEventListener("keydown", (e) => {
      if (e.key === " " && !e.repeat) this.stop();
    });
    // Escape is STOP from anywhere on the page: no need to find the button first.
    document.addEventListener("keydown", (e) => {
      if (e.key === "Escape" && !e.repeat && $("pairing").hidden) {
        e.preventDefault();
        this.stop();
      }
    });
    $("power").addEventListener("click", () => this.togglePower());
    $("pair").addEventListener("click", () => this.togglePairCard());
    for (const button of this.actionButtons()) {
      button.addEventListener("click", () => this.confirm(button.dataset.action));
    }
    $("cancel").addEventListener("click", () => this.cancel());
    $("takeover").addEventListener("click", () => this.conn.send({ type: "takeover" }));
    $("zoom").addEventListener("click", () => this.stepZoom());
    $("scan").addEventListener("click", () => this.toggleScan());
    const dwell = $("scan-dwell");
    for (const seconds of DWELL_CHOICES_S) {
      const option = new Option(String(seconds), String(seconds));
      option.selected = seconds === this.scanning.dwellS;
      dwell.add(option);
    }
    dwell.addEventListener("change", () => this.scanning.setDwell(Number(dwell.value)));
    // Capture, before any control sees the key: while scanning, the switch is the user's voice.
    document.addEventListener("keydown", (e) => this.scanKey(e), true);
    document.addEventListener(
      "keyup",
      (e) => {
        if (e.key === " " && this.swallowSpaceUp) {
          this.swallowSpaceUp = false;
          e.preventDefault();
        }
      },
      true,
    );
  }

  stop() {
    this.releaseSticks();
    this.scanning.stop();
    this.clearPreview();
    this.startedAtMs = null;
    this.question.close();
    this.conn.send({ type: "stop" });
    this.post("/api/stop", {}, true); // second path: the socket may be half dead
    $("stop").classList.add("sent");
    setTimeout(() => $("stop").classList.remove("sent"), 600);
  }

  togglePower() {
    if (!this.mayControl()) return;
    const on = !(this.status?.powered ?? false);
    if (on) this.setPower(true);
    else if (!this.question.open) {
      this.pairCard.close(); // one card over the picture at a time
      this.question.ask();
    }
  }

  setPower(on) {
    if (!this.mayControl()) return;
    if (!this.command({ type: "power", on }, "/api/power", { on })) return;
    this.powerWanted = on;
    clearTimeout(this.powerTimer);
    this.powerTimer = setTimeout(() => {
      if (this.powerWanted === on) {
        this.powerWanted = null;
        this.notify(on ? "The arm did not switch on." : "The arm did not switch off.");
        this.render();
      }
    }, POWER_WAIT_MS);
    this.render();
  }

  /** The confirm card's action buttons, in their order on the card. */
  actionButtons() {
    return [$("confirm"), $("confirm-hold"), $("confirm-knock")];
  }

  confirm(kind = "press") {
    const p = this.preview;
    if (!p || p.phase !== "shown" || !this.mayControl() || !p.actions.includes(kind)) return;
    const body = { x: p.x, y: p.y, frame_seq: p.seq, snap_radius_px: p.reachPx, ...ACTION_FIELDS[kind] };
    if (!this.command({ type: "target", ...body, confirm: true }, "/api/target", body)) return;
    this.preview = { ...p, phase: "starting" };
    this.render();
  }

  cancel() {
    if (this.preview && !TASK_STATES.has(this.status?.state)) {
      this.clearPreview();
      this.scanning.resume(); // not that one: offer the next
      return;
    }
    this.command({ type: "cancel" }, "/api/cancel", {});
  }

  // target ------------------------------------------------------------------------------

  bindVideo() {
    this.gestures = new PictureGestures(this.view, {
      tap: (x, y) => this.tap(x, y),
      doubleTap: (x, y) => this.doubleTap(x, y),
    });
  }

  tap(clientX, clientY) {
    if (!this.mayChoose()) return;
    const p = this.view.pixelAt(clientX, clientY);
    if (p) this.choose(p.x, p.y);
  }

  /** Zoom in there, or back out: the first tap's choice is taken back, it was half of this. */
  doubleTap(clientX, clientY) {
    if (this.preview && this.preview.phase !== "starting") {
      if (!this.preview.answered) this.quietAnswers += 1;
      this.clearPreview();
      this.render();
    }
    this.notice.clear();
    const at = this.view.pixelAt(clientX, clientY);
    if (this.view.zoom > 1 || !at) this.view.setZoom(1);
    else this.view.setZoom(2, at);
  }

  /** The zoom button: 1×, 2×, 3×, then the whole picture again; around the choice if any. */
  stepZoom() {
    const zoom = this.view.zoom;
    const next = zoom >= MAX_ZOOM ? 1 : Math.floor(zoom) + 1;
    const p = this.preview;
    this.view.setZoom(next, p && this.view.zoom === 1 ? { x: p.x, y: p.y } : undefined);
  }

  renderZoom(zoom) {
    const level = `${Math.round(zoom * 10) / 10}×`;
    setText($("zoom-text"), zoom > 1 ? `Zoom ${level}` : "Zoom");
    $("zoom").setAttribute("aria-pressed", String(zoom > 1));
    $("video").setAttribute(
      "aria-label",
      zoom > 1
        ? `Live camera picture, enlarged ${level}: tap a button in it to choose it`
        : "Live camera picture: tap a button in it to choose it",
    );
  }

  // scanning ----------------------------------------------------------------------------

  toggleScan() {
    if (this.scanning.active) this.scanning.stop();
    else if (this.mayChoose()) this.scanning.start();
  }

  /** Space or Enter with the focus on Scan (or nowhere, or on the picture) is the switch. */
  scanKey(e) {
    if (!this.scanning.active || (e.key !== " " && e.key !== "Enter")) return;
    const at = document.activeElement;
    if (!(at === document.body || at === $("scan") || at === $("video"))) return;
    e.preventDefault();
    e.stopPropagation();
    if (e.key === " ") this.swallowSpaceUp = true;
    if (!e.repeat) this.scanSwitch();
  }

  /** The switch: take the button on offer; with a choice shown, press it. */
  scanSwitch() {
    const p = this.preview;
    if (p?.phase === "shown") {
      const offered = this.actionOffer;
      if (offered === $("cancel")) this.cancel();
      else this.confirm(offered?.dataset.action ?? p.actions[0]);
      return;
    }
    const button = this.scanning.current;
    if (p || !button || !this.mayChoose()) return; // an answer is on its way, or nothing to take
    this.scanning.pause();
    this.choose(button.x, button.y, this.scanning.source);
  }

  /** The buttons the vision finds in the picture on screen, and a copy of that picture. */
  async listButtons() {
    const seq = this.view.seq;
    const frame = this.view.snapshot();
    try {
      const query = seq === null ? "" : `?frame_seq=${seq}`;
      const r = await fetch(`/api/buttons${query}`, { headers: this.authHeaders(), cache: "no-store" });
      const body = await r.json().catch(() => ({}));
      if (!r.ok) {
        this.notify(body.error || `The arm could not look for buttons (${r.status}).`);
        return null;
      }
      return { ...body, frame };
    } catch {
      this.notify("Not connected to the arm.");
      return null;
    }
  }

  /** Ring the button on offer, and keep it in sight when the picture is enlarged. */
  offer(button) {
    this.view.setHighlight(button ? { x: button.x, y: button.y, r: button.radius_px } : null);
    if (button && this.view.zoom > 1) this.view.setZoom(this.view.zoom, button);
  }

  /** Whether a button may be chosen now; says why not. */
  mayChoose() {
    if (!this.conn.open) return this.refuse("Not connected to the arm.");
    if (!this.view.live) return this.refuse("The picture is not live: wait for the image.");
    if (!this.mayControl()) return false;
    if (this.status?.powered === false) return this.refuse("Switch the arm on first (Arm button).");
    if (TASK_STATES.has(this.status?.state)) {
      return this.refuse("A press is running: Cancel or STOP it first.");
    }
    return true;
  }

  /**
   * Ask the arm about frame pixel (x, y) of the picture on screen. A tap comes here; so can
   * other ways of pointing at a button (a scanning mode, buttons listed by the server).
   */
  choose(px, py, source = { seq: this.view.seq, frame: this.view.snapshot() }) {
    // A new choice: how the last press ended, and any notice about it, are old news now.
    this.outcomeSetAside = outcomeKey(this.status);
    this.startedAtMs = null;
    this.notice.clear();
    const x = Math.round(px * 10) / 10;
    const y = Math.round(py * 10) / 10;
    const seq = source.seq;
    const reachPx = Math.round(this.view.imagePxPerCssPx() * REACH_CSS_PX * 10) / 10;
    this.preview = {
      phase: "asking",
      x,
      y,
      tap: [x, y],
      seq,
      reachPx,
      snapped: false,
      answered: false,
      actions: ALL_ACTIONS, // what the tap allows: a bare surface only a knock
      frame: source.frame, // the picture the user chose in, for the close-up
    };
    this.view.setMarker({ x, y, kind: "pending" });
    // Asked as a knock, which needs no button: the answer says whether one is there (every
    // action) or only a bare surface (a knock), where a press would be refused.
    const ask = { x, y, frame_seq: seq, confirm: false, snap_radius_px: reachPx, action: "knock" };
    this.conn.send({ type: "target", ...ask });
    clearTimeout(this.previewTimer);
    this.previewTimer = setTimeout(() => {
      if (this.preview?.phase === "asking") this.showPreview(x, y, false, false);
    }, PREVIEW_WAIT_MS);
    this.render();
  }

  /** Whether a target_preview message answers the tap now on screen (not an earlier one). */
  previewAnswers(msg) {
    const p = this.preview;
    if (!p || p.answered || p.phase === "starting") return false;
    if (!Array.isArray(msg.tap)) return p.phase === "asking"; // no echo: only an in-time answer
    return Math.abs(msg.tap[0] - p.tap[0]) < 0.05 && Math.abs(msg.tap[1] - p.tap[1]) < 0.05;
  }

  showPreview(x, y, snapped, answered, radiusPx = BUTTON_RADIUS_PX, actions = ALL_ACTIONS) {
    if (!this.preview) return;
    this.preview = { ...this.preview, phase: "shown", x, y, snapped, answered, actions };
    this.view.setMarker({ x, y, kind: "preview" });
    // The close-up goes to the bottom corner away from the ring, so it hides neither.
    const left = this.view.onCanvas(x, y)[0] > this.view.canvas.width / 2;
    this.closeUp.show(this.preview.frame, x, y, radiusPx, left);
    this.render();
    this.offerActions();
  }

  /**
   * While scanning, the choice's actions and Cancel are offered in turn, each for the dwell
   * (ringed, and said); the switch takes the one on offer. The focus stays on the switch.
   */
  offerActions() {
    clearInterval(this.actionTimer);
    this.actionTimer = null;
    this.setActionOffer(null);
    if (!this.scanning.active || this.preview?.phase !== "shown") return;
    let index = 0;
    this.setActionOffer(this.offerable()[0] ?? null);
    this.actionTimer = setInterval(() => {
      const list = this.offerable();
      if (!this.scanning.active || this.preview?.phase !== "shown" || list.length === 0) {
        this.offerActions();
        return;
      }
      index = (index + 1) % list.length;
      this.setActionOffer(list[index]);
    }, this.scanning.dwellS * 1000);
  }

  /** The buttons a scan offers on the confirm card: the shown actions, then Cancel. */
  offerable() {
    return [...this.actionButtons(), $("cancel")].filter((b) => !b.hidden && !b.disabled);
  }

  setActionOffer(button) {
    for (const b of [...this.actionButtons(), $("cancel")]) b.classList.toggle("offered", b === button);
    this.actionOffer = button;
  }

  clearPreview() {
    clearInterval(this.actionTimer);
    this.actionTimer = null;
    this.setActionOffer(null);
    clearTimeout(this.previewTimer);
    this.preview = null;
    this.view.setMarker(null);
    this.closeUp.clear();
  }

  // joysticks ---------------------------------------------------------------------------

  mayJog() {
    if (!this.conn.open) return this.refuse("Not connected to the arm.");
    if (!this.mayControl()) return false;
    if (this.status?.powered === false) return this.refuse("Switch the arm on first (Arm button).");
    if (TASK_STATES.has(this.status?.state)) {
      return this.refuse("A press is running: Cancel it first to move the camera.");
    }
    return true;
  }

  /** Keys jog with the focus on a stick or on nothing; on a control they do that control's work. */
  keysJogAt(target) {
    if ($("jog").hidden || !$("pairing").hidden) return false;
    return target === document.body || Boolean(target.classList?.contains("stick"));
  }

  onStick(active) {
    const anyHeld = this.translate.active || this.rotate.active;
    if (anyHeld && this.jogTimer === null) {
      this.jogTimer = setInterval(() => this.sendJog(), JOG_PERIOD_MS);
    }
    if (!anyHeld && this.jogTimer !== null) {
      clearInterval(this.jogTimer);
      this.jogTimer = null;
    }
    // A release sends its zero at once; a new touch starts moving at once.
    if (!active || !this.lastJogMs || performance.now() - this.lastJogMs > JOG_PERIOD_MS) {
      this.sendJog();
    }
  }

  /** Camera-frame jog: x right, y down, z forward (docs/design.md §4), normalised and speed-scaled. */
  jogVector() {
    const s = this.speed.value;
    const t = this.translate.value;
    const r = this.rotate.value;
    const q = (v) => Math.round(Math.max(-1, Math.min(1, v * s)) * 1000) / 1000 + 0;
    // Stick up (screen y < 0) moves the camera up (camera -y) and forward (+z); stick right turns
    // the view right, a positive rotation about the camera's downward y axis.
    return { linear: [q(t.x), q(t.y), q(-r.y)], angular: [0, q(r.x), 0] };
  }

  sendJog() {
    this.lastJogMs = performance.now();
    const jog = { type: "jog", ...this.jogVector() };
    if (!this.conn.send(jog) && jog.linear.every((v) => v === 0) && jog.angular[1] === 0) {
      this.post("/api/jog", { linear: jog.linear, angular: jog.angular }, true);
    }
  }

  releaseSticks() {
    this.keys.forget();
    this.translate.release();
    this.rotate.release();
  }

  bindPageLifecycle() {
    const hide = () => {
      const wasHeld = this.translate.active || this.rotate.active;
      this.releaseSticks();
      if (wasHeld) this.post("/api/jog", { linear: [0, 0, 0], angular: [0, 0, 0] }, true);
    };
    document.addEventListener("visibilitychange", () => {
      if (document.visibilityState === "hidden") hide();
      else this.conn.retryNow();
    });
    window.addEventListener("pagehide", hide);
    window.addEventListener("blur", hide);
  }

  // control -----------------------------------------------------------------------------

  mayControl() {
    if (this.controller === false) return this.refuse("View only: tap “Take control” first.");
    return true;
  }

  /** Say why an action is refused; false, for the caller to return. */
  refuse(text) {
    this.notify(text);
    return false;
  }

  // rendering ---------------------------------------------------------------------------

  notify(text) {
    this.notice.show(text);
  }

  /** Set-up left to do is said in full once per page, with the first status that lists it. */
  sayFirstSetup(status) {
    if (this.setupSaid || !Array.isArray(status.setup) || status.setup.length === 0) return;
    this.setupSaid = true;
    this.notify(status.setup.map((step) => step.text).join(" "));
  }

  render() {
    const s = this.status;
    const open = this.conn.open;
    const fresh = open && s !== null && performance.now() - this.statusAtMs < STATUS_STALE_MS;
    document.body.dataset.connection = open ? "open" : this.conn.stopped ? "rejected" : "closed";
    document.body.dataset.controller = this.controller === null ? "unknown" : String(this.controller);
    this.renderConnection(open);
    this.renderStatus(s, fresh);
    this.renderPower(s, fresh);
    this.renderControl(open);
    this.renderTask(s);
    const viewOnly = open && this.controller === false;
    if (viewOnly || (fresh && s.powered === false)) this.question.close(); // nothing left to ask
  }

  renderConnection(open) {
    const el = $("conn");
    const text = $("conn-text");
    if (open) {
      const rtt = this.conn.rttMs;
      const slow = rtt !== null && rtt > 300;
      el.dataset.level = slow ? "warn" : "ok";
      setText(text, rtt === null ? "Online" : `${slow ? "Slow" : "Online"} ${rtt.toFixed(0)} ms`);
    } else if (this.conn.retryAtMs > performance.now()) {
      el.dataset.level = "bad";
      const s = Math.ceil((this.conn.retryAtMs - performance.now()) / 1000);
      setText(text, `Offline, retry ${s} s`);
    } else {
      el.dataset.level = "warn";
      setText(text, "Connecting…");
    }
  }

  renderStatus(s, fresh) {
    const statusEl = $("status");
    statusEl.dataset.state = s?.state ?? "unknown";
    if (!s) {
      setText($("status-main"), this.conn.open ? "Waiting for the arm…" : "Connecting…");
      $("status-details").replaceChildren();
      return;
    }
    const now = performance.now();
    const [words, group] = fresh
      ? this.headline(s)
      : ["No news from the arm: not connected.", "stale"];
    // The live region hears only what got past the steadying: a change of what happens.
    const main = this.steady.headline(words, group, now);
    setText($("status-main"), main);
    statusEl.classList.toggle("long", main.length > 70);
    statusEl.classList.toggle("fault", s.state === "fault" || Boolean(s.fault));
    statusEl.classList.toggle("stale", !fresh);
    const facts = fresh ? details(s, this.steady.sticky("paced", isPaced(s), now)) : [];
    const box = $("status-details");
    if (box.dataset.facts !== facts.join("|")) {
      box.dataset.facts = facts.join("|");
      box.replaceChildren(
        ...facts.map((text) => {
          const chip = document.createElement("span");
          chip.className = "chip";
          chip.textContent = text;
          return chip;
        }),
      );
    }
  }

  /**
   * The server's words and their group (see status.js's headlineGroup), unless this page knows
   * better: a choice is open, or was made since. The page's own words are its user's doing and
   * show at once, each a group of its own.
   */
  headline(s) {
    const server = [headline(s), headlineGroup(s)];
    if (TASK_STATES.has(s.state) || s.state === "fault" || s.powered === false) return server;
    const own = this.ownWords(s);
    return own === null ? server : [own, `page ${own}`];
  }

  ownWords(s) {
    const p = this.preview;
    const starting = this.startedAtMs !== null && performance.now() - this.startedAtMs < STARTING_MS;
    if (p?.phase === "asking") return "Looking for the button you tapped…";
    if (p?.phase === "starting" || starting) return "Starting the press…";
    if (p) {
      return p.snapped
        ? "The ring shows the button you chose."
        : "The ring shows the point you tapped.";
    }
    if (this.scanning.active) return "Scanning: the white ring goes from button to button.";
    if (this.outcomeSetAside !== null && this.outcomeSetAside === outcomeKey(s)) return READY_WORDS;
    return null;
  }

  renderPower(s, fresh) {
    const btn = $("power");
    const powered = fresh ? s.powered : null;
    btn.dataset.powered = powered === null ? "unknown" : String(powered);
    btn.setAttribute("aria-pressed", String(powered === true));
    if (this.powerWanted !== null && powered !== this.powerWanted) {
      setText(btn, this.powerWanted ? "Arm: switching on…" : "Arm: switching off…");
    } else if (powered === null) {
      setText(btn, "Arm: ?");
    } else {
      setText(btn, powered ? "Arm: ON" : "Arm: OFF");
    }
    btn.title = powered
      ? "The arm reports power on. Tap to switch it off (you are asked first)."
      : "Tap to switch the arm on.";
  }

  renderControl(open) {
    const banner = $("control-banner");
    const viewOnly = open && this.controller === false;
    banner.hidden = !viewOnly;
    if (viewOnly) {
      setText(
        $("control-text"),
        this.controllerId === null
          ? "Nobody is in control."
          : "View only: another device is in control.",
      );
    }
    $("takeover").disabled = !viewOnly;
    document.body.classList.toggle("view-only", viewOnly);
  }

  renderTask(s) {
    const running = TASK_STATES.has(s?.state);
    const p = this.preview;
    const viewOnly = this.conn.open && this.controller === false;
    $("task").hidden = viewOnly || !(running || p);
    const scanning = this.scanning.active;
    $("jog").hidden = viewOnly || running || Boolean(p) || scanning;
    $("scan-card").hidden = viewOnly || running || Boolean(p) || !scanning;
    $("scan").setAttribute("aria-pressed", String(scanning));
    for (const button of this.actionButtons()) {
      button.hidden = running || (p?.phase === "shown" && !p.actions.includes(button.dataset.action));
      button.disabled = !(p && p.phase === "shown");
    }
    const title = $("task-title");
    title.hidden = running; // the status line above already says what is happening
    if (running) {
      setText(title, "");
    } else if (p?.phase === "asking") {
      setText(title, "Finding the button…");
    } else if (p?.phase === "starting") {
      setText(title, "Starting…");
    } else if (p?.snapped) {
      setText(title, "Press this button?");
    } else if (p?.phase === "shown" && !p.actions.includes("press")) {
      setText(title, "Knock here? (no button there)");
    } else if (p) {
      setText(title, p.answered ? "Press here? (no button found)" : "Press here? (still looking…)");
    }
    const knocking = running && s?.task?.action === "knock";
    setText($("cancel-text"), running ? (knocking ? "Cancel knock" : "Cancel press") : "Cancel");
    const order = ["mapping", "approaching", knocking ? "knocking" : "pressing", "retracting"];
    const at = order.indexOf(s?.state === "selecting" ? "mapping" : s?.state);
    const pressStep = document.querySelector("#task-steps li[data-step=pressing], #task-steps li[data-step=knocking]");
    pressStep.dataset.step = knocking ? "knocking" : "pressing";
    setText(pressStep, knocking ? "Knock" : "Press");
    for (const li of document.querySelectorAll("#task-steps li")) {
      const i = order.indexOf(li.dataset.step);
      li.className = !running ? "" : i < at ? "done" : i === at ? "current" : "";
      if (running && i === at) li.setAttribute("aria-current", "step");
      else li.removeAttribute("aria-current");
    }
    $("task-steps").hidden = !running;
  }
}

function showPairing(reason) {
  if (reason) $("pairing-reason").textContent = reason;
  $("pairing").hidden = false;
  $("app").hidden = true; // nothing of the unpaired app behind the card may be reached by Tab
  $("pairing-form").addEventListener("submit", (e) => {
    e.preventDefault();
    const token = tokenFromText($("pairing-input").value);
    if (!token) {
      $("pairing-reason").textContent = "That is not a wheelarm link. It ends in #token=…";
      return;
    }
    storeToken(token);
    window.location.replace(window.location.pathname);
  });
}

const token = takeToken();
if (token) {
  new Gui(token);
} else {
  showPairing(null);
}
