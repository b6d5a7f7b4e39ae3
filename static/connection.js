// WebSocket to /ws: JSON commands out, status/events and binary frames in; heartbeat, reconnect.

const PING_PERIOD_MS = 2000;
const SILENCE_LIMIT_MS = 6000; // no message at all for this long: the link is dead
const BACKOFF_START_MS = 500;
const BACKOFF_MAX_MS = 8000;

export class Connection {
  /**
   * @param {object} opts
   * @param {string} opts.token pairing token, offered as a subprotocol (a URL would be logged)
   * @param {(msg: object) => void} opts.onMessage every JSON message from the server
   * @param {(seq: number, jpeg: ArrayBuffer) => void} opts.onFrame every binary frame
   * @param {(state: string, info: object) => void} opts.onState open/connecting/closed changes
   * @param {() => Promise<boolean>} opts.tokenRejected asked after a failed connect
   */
  constructor({ token, onMessage, onFrame, onState, tokenRejected }) {
    this.token = token;
    this.onMessage = onMessage;
    this.onFrame = onFrame;
    this.onState = onState;
    this.tokenRejected = tokenRejected;
    this.ws = null;
    this.attempt = 0;
    this.rttMs = null;
    this.lastMessageMs = 0;
    this.pingTimer = null;
    this.retryTimer = null;
    this.retryAtMs = 0;
    this.stopped = false;
  }

  get open() {
    return this.ws !== null && this.ws.readyState === WebSocket.OPEN;
  }

  url() {
    const scheme = window.location.protocol === "https:" ? "wss:" : "ws:";
    return `${scheme}//${window.location.host}/ws`;
  }

  /** Browsers cannot set a WebSocket's headers: the token rides as a second subprotocol. */
  protocols() {
    const bytes = new TextEncoder().encode(this.token);
    const base64 = btoa(String.fromCharCode(...bytes));
    const base64url = base64.replaceAll("+", "-").replaceAll("/", "_").replace(/=+$/, "");
    return ["wheelarm", `wheelarm.bearer.${base64url}`];
  }

  connect() {
    if (this.stopped) return;
    clearTimeout(this.retryTimer);
    this.onState("connecting", { attempt: this.attempt });
    const ws = new WebSocket(this.url(), this.protocols());
    ws.binaryType = "arraybuffer";
    let opened = false;
    ws.onopen = () => {
      opened = true;
      this.attempt = 0;
      this.lastMessageMs = performance.now();
      this.rttMs = null;
      this.onState("open", {});
      this.ping();
      this.pingTimer = setInterval(() => this.heartbeat(), PING_PERIOD_MS);
    };
    ws.onmessage = (event) => this.receive(event.data);
    ws.onclose = () => {
      clearInterval(this.pingTimer);
      if (this.ws === ws) this.ws = null;
      this.onState("closed", { retryAtMs: null });
      this.scheduleRetry(opened);
    };
    ws.onerror = () => {
      // onclose follows and does the work; nothing useful is in the error event
    };
    this.ws = ws;
  }

  async scheduleRetry(wasOpen) {
    if (this.stopped) return;
    if (!wasOpen && (await this.tokenRejected())) {
      this.stopped = true;
      this.onState("rejected", {});
      return;
    }
    const base = Math.min(BACKOFF_MAX_MS, BACKOFF_START_MS * 2 ** this.attempt);
    const delayMs = base * (0.75 + 0.5 * Math.random()); // jitter: phones do not retry in step
    this.attempt += 1;
    this.retryAtMs = performance.now() + delayMs;
    this.onState("closed", { retryAtMs: this.retryAtMs });
    this.retryTimer = setTimeout(() => this.connect(), delayMs);
  }

  receive(data) {
    this.lastMessageMs = performance.now();
    if (data instanceof ArrayBuffer) {
      if (data.byteLength <= 8) return;
      const seq = new DataView(data).getUint32(0, true);
      this.onFrame(seq, data.slice(8));
      return;
    }
    let msg;
    try {
      msg = JSON.parse(data);
    } catch {
      return;
    }
    if (msg.type === "pong" && typeof msg.t === "number") {
      this.rttMs = performance.now() - msg.t;
    }
    this.onMessage(msg);
  }

  ping() {
    this.send({ type: "ping", t: performance.now() });
  }

  heartbeat() {
    if (performance.now() - this.lastMessageMs > SILENCE_LIMIT_MS) {
      this.ws?.close(4000, "no heartbeat");
      return;
    }
    this.ping();
  }

  /** Send one JSON command; false when the socket is not open (caller may fall back to HTTP). */
  send(message) {
    if (!this.open) return false;
    this.ws.send(JSON.stringify(message));
    return true;
  }

  /** Reconnect now (e.g. the page became visible again) instead of waiting for the backoff. */
  retryNow() {
    if (this.stopped || this.ws !== null) return;
    this.attempt = 0;
    this.connect();
  }
}
