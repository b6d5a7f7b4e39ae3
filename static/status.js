// Status in plain words: what the arm is doing, how far the target is, how sure the vision is.

export const TASK_STATES = new Set([
  "selecting",
  "mapping",
  "approaching",
  "pressing",
  "knocking",
  "retracting",
]);

// "Tap a button" alone could mean a button on this screen: the words say which one.
export const READY_WORDS = "Ready: tap a button in the picture.";

export const BUSY_WORDS = "The computer is busy: going slowly…";

// A new headline within the same state shows only once it has held this long, and the one
// shown stays at least HOLD_MS: causes that alternate every cycle never reach the screen (or a
// screen reader). A new state, a problem or the power shows at once.
const SETTLE_MS = 1500;
const HOLD_MS = 4000;
// A fact that comes and goes with each control cycle (the vision holding the arm back) stays
// this long after it was last true.
const STICKY_MS = 3000;

const STATE_WORDS = {
  idle: READY_WORDS,
  jogging: "Moving the camera.",
  selecting: "Starting the press…",
  mapping: "Measuring the wall…",
  approaching: "Moving to the button…",
  pressing: "Pressing the button…",
  knocking: "Knocking…",
  retracting: "Moving the arm back…",
  done: "Done.",
  aborted: "Gave up on the press.",
  stopped: "Stopped. To go on, tap a button in the picture.",
  fault: "Problem: the arm is halted.",
};

// Only a map in trouble is news during a task; before one there is none to speak of.
const MAP_WORDS = {
  dodgy: "3D view unsure",
  lost: "3D view lost",
};

const DEVICE_WORDS = {
  camera: "Camera",
  range: "Distance sensor",
  contact: "Finger sensor",
  arm: "Arm",
};

// The motion layer's verdict on its last cycle (/api/status motion.motion); "ok" and
// "stale_command" (the normal rest after a jog) say nothing.
const MOTION_WORDS = {
  decelerate_singularity: "Arm nearly stretched out: slowing down",
  halt_singularity: "Arm stretched out: it will not go further that way — move back",
  joint_bound: "A joint is at its limit: move another way",
  unpowered: "Arm is off (power)",
  contact: "The finger touches something: it will not go further that way — move it back",
};

// The vision holding the arm back (waiting for a fresh view, or slowed by a slow one) changes
// from cycle to cycle: one steady fact says it, never the headline.
const PACED = new Set(["slow_vision", "waiting_for_vision"]);
export const PACED_WORDS = "Slowed by the camera";

const SONAR_TROUBLE = {
  no_echo: "no echo",
  out_of_range: "out of range",
  stale: "no new readings",
};

function cm(metres) {
  return `${(metres * 100).toFixed(metres < 0.1 ? 1 : 0)} cm`;
}

/** Headline for the status line. */
export function headline(status) {
  let text = STATE_WORDS[status.state] ?? `State: ${status.state}`;
  const last = status.last_task;
  if ((status.state === "done" || status.state === "aborted") && last) {
    const took = typeof last.duration_s === "number" ? ` in ${last.duration_s.toFixed(0)} s` : "";
    if (status.state === "done") text = `Done: ${doneWords(last, took)}${took}.`;
    else text = `Gave up on the ${taskNoun(last)}${last.reason ? `: ${last.reason}` : ""}.`;
  }
  const task = status.task;
  if (status.state === "approaching" && task?.action === "knock") text = "Moving to the spot…";
  if (status.state === "pressing" && task?.action === "hold") {
    text = `Holding the button pressed (${task.hold_s} s)…`;
  }
  if (status.state === "knocking" && task) text = `Knocking: ${task.knocked} of ${task.knocks}…`;
  if (status.state === "fault" && status.fault) text = `Problem: ${status.fault}. The arm is halted.`;
  if (status.state === "mapping") text = mappingWords(status);
  // A computer that runs the whole task slowly says so (the server holds that verdict with
  // hysteresis); the vision's cycle-by-cycle pace is a fact under the headline instead.
  if (TASK_STATES.has(status.state) && task?.busy) text = BUSY_WORDS;
  const backoff = status.motion?.mode === "backoff" ? status.motion.backoff : null;
  if (backoff) text = `Problem: ${backoff}. Backing the finger off…`;
  // While jogging, what limits the motion is the news: "Moving the camera" would be false.
  const motion = motionWords(status);
  if (status.state === "jogging" && motion) text = `${motion}.`;
  if (saysPowerOff(status)) text = "The arm is off: tap “Arm” to switch it on.";
  return text;
}

/** What an ended task did, naming the button by its place when the server knows it:
 * "pressed the button at the top left", "held the button on the right 4 s", "knocked 3×". */
function doneWords(last, took) {
  if (last.action === "knock") return `knocked ${last.knocked}×`;
  const button = last.button ? `the button ${last.button}` : "the button";
  if (last.action === "hold") return `held ${button} ${last.hold_s} s${took ? "," : ""}`;
  return `pressed ${button}`;
}

/** What the headline's words belong to: within one group a change waits until it holds. */
export function headlineGroup(status) {
  if (saysPowerOff(status)) return "off";
  if (status.motion?.mode === "backoff" && status.motion.backoff) return "backoff";
  // Each knock is news; so is a limit the stick runs into while jogging (the hand wants it now).
  if (status.state === "knocking") return `knocking ${status.task?.knocked}`;
  if (status.state === "jogging") return `jogging ${motionWords(status) ?? ""}`;
  return status.state;
}

/** Whether the vision held the arm back in the motion layer's last cycle. */
export function isPaced(status) {
  return PACED.has(status.motion?.motion);
}

/** Lets a headline change only when what it says has settled (see SETTLE_MS and HOLD_MS). */
export class SteadyWords {
  constructor() {
    this.shown = null;
    this.group = null;
    this.shownAtMs = 0;
    this.candidate = null;
    this.candidateAtMs = 0;
    this.seenAtMs = new Map(); // sticky facts: when each was last true
  }

  /** The headline to show now, given the words for the latest status and their group. */
  headline(text, group, nowMs) {
    if (this.shown === null || group !== this.group) return this.show(text, group, nowMs);
    if (text === this.shown) {
      this.candidate = null;
      return this.shown;
    }
    if (text !== this.candidate) {
      this.candidate = text;
      this.candidateAtMs = nowMs;
    }
    const settled = nowMs - this.candidateAtMs >= SETTLE_MS;
    if (settled && nowMs - this.shownAtMs >= HOLD_MS) return this.show(text, group, nowMs);
    return this.shown;
  }

  show(text, group, nowMs) {
    this.shown = text;
    this.group = group;
    this.shownAtMs = nowMs;
    this.candidate = null;
    return text;
  }

  /** Whether a fact that flickers with each cycle is still to be shown (true within STICKY_MS). */
  sticky(key, present, nowMs) {
    if (present) this.seenAtMs.set(key, nowMs);
    const seen = this.seenAtMs.get(key);
    return seen !== undefined && nowMs - seen < STICKY_MS;
  }
}

function taskNoun(last) {
  return last.action === "knock" ? "knock" : last.action === "hold" ? "hold" : "press";
}

/** Mapping waits for the distance sensor's readings before it trusts the map's size. */
function mappingWords(status) {
  const trouble = SONAR_TROUBLE[status.range_status];
  if (trouble) return `Waiting for the distance sensor: ${trouble}…`;
  const scale = status.scale;
  if (status.map?.quality === "good" && scale && scale.converged !== true) {
    return "Waiting for the distance sensor to measure the wall…";
  }
  return STATE_WORDS.mapping;
}

function saysPowerOff(status) {
  return status.powered === false && !TASK_STATES.has(status.state) && status.state !== "fault";
}

/** Why the arm moves slower or not at all, from the motion layer's last cycle; else null. */
export function motionWords(status) {
  const verdict = status.motion?.motion;
  return typeof verdict === "string" ? (MOTION_WORDS[verdict] ?? null) : null;
}

/** Distance from the camera to the target, else the sonar range; null when neither is known. */
export function distanceM(status) {
  const c = status.target?.camera_m;
  if (Array.isArray(c) && c.length === 3 && c.every(Number.isFinite)) return Math.hypot(...c);
  return null;
}

/**
 * Short facts for the second status line, each one readable alone, in plain words; only what
 * matters in the state the arm is in. ``paced`` says whether the vision has held the arm back
 * lately (a steady fact, see ``SteadyWords.sticky``).
 */
export function details(status, paced = isPaced(status)) {
  const out = [];
  const inTask = TASK_STATES.has(status.state);
  const knock = status.task?.action === "knock";
  const motion = motionWords(status);
  if (motion && status.state !== "jogging" && !saysPowerOff(status)) out.push(motion);
  if (inTask && paced && !status.task?.busy) out.push(PACED_WORDS);
  const target = distanceM(status);
  const sonarOk = !SONAR_TROUBLE[status.range_status];
  if (inTask && !knock) {
    // One fact, so that the line holds two rows: where the button is, or that it is not seen.
    if (!status.target?.tracking) out.push("Button out of sight");
    else if (target !== null) out.push(`Button ${cm(target)} away`);
  } else if (typeof status.range_m === "number" && sonarOk) {
    out.push(`Wall ${cm(status.range_m)} away`);
  }
  if (inTask && !sonarOk && status.state !== "mapping") out.push("No echo from the wall");
  const map = inTask && !knock ? MAP_WORDS[status.map?.quality] : undefined;
  if (map) out.push(map);
  const scale = status.scale;
  if (status.state === "mapping" && scale) {
    // The server trusts the distance after vision.scale_min_samples sonar readings.
    const n = scale.samples ?? 0;
    out.push(scale.converged === true ? "Distance measured" : `Measuring distance: ${n} readings`);
  }
  const contact = status.contact;
  const pushing = ["pressing", "knocking"].includes(status.state);
  if (contact && (pushing || contact.contact || (inTask && contact.force_n > 0.1))) {
    if (typeof contact.force_n === "number") out.push(`Force ${contact.force_n.toFixed(1)} N`);
    else if (typeof contact.force === "number") out.push(`Force ${(contact.force * 100).toFixed(0)} %`);
    if (contact.contact) out.push("Finger touching");
  }
  // Set-up left to do (a new arm's finger) is said between tasks, where it cannot distract.
  if (!inTask && status.state !== "fault") {
    for (const step of status.setup ?? []) if (step?.short) out.push(step.short);
  }
  for (const [device, health] of Object.entries(status.health ?? {})) {
    if (health && health.ok === false) {
      out.push(`${DEVICE_WORDS[device] ?? device}: ${health.message || "not working"}`);
    }
  }
  return out;
}
