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

const STATE_WORDS = {
  idle: READY_WORDS,
  jogging: "Moving the camera.",
  selecting: "Locking on to the button…",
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

const MAP_WORDS = {
  uninitialized: "not started",
  good: "good",
  dodgy: "unsure",
  lost: "lost",
};

// The motion layer's verdict on its last cycle (/api/status motion.motion); "ok" and
// "stale_command" (the normal rest after a jog) say nothing.
const MOTION_WORDS = {
  decelerate_singularity: "Arm nearly stretched out: slowing down",
  halt_singularity: "Arm stretched out: it will not go further that way — move back",
  joint_bound: "A joint is at its limit: move another way",
  unpowered: "Arm is off (power)",
  contact: "The finger touches something: it will not go further that way — move it back",
  waiting_for_vision: "Waiting for the camera to catch up",
};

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
    if (status.state === "done") text = `Done: ${doneWords(last)}${took}.`;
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
  // A press that waits for (or is slowed by) the vision is not simply "moving". A computer
  // that runs the whole task slowly says so, and that steadier word wins over the per-cycle ones.
  const verdict = status.motion?.motion;
  if (TASK_STATES.has(status.state) && task?.busy) {
    text = BUSY_WORDS;
  } else if (TASK_STATES.has(status.state) && verdict === "waiting_for_vision") {
    text = "Waiting for the camera to catch up…";
  } else if (TASK_STATES.has(status.state) && verdict === "slow_vision") {
    text = `Vision is slow${visionRate(status)}: moving slowly…`;
  }
  const backoff = status.motion?.mode === "backoff" ? status.motion.backoff : null;
  if (backoff) text = `Problem: ${backoff}. Backing the finger off…`;
  // While jogging, what limits the motion is the news: "Moving the camera" would be false.
  const motion = motionWords(status);
  if (status.state === "jogging" && motion) text = `${motion}.`;
  if (saysPowerOff(status)) text = "The arm is off: tap “Arm” to switch it on.";
  return text;
}

/** What an ended task did, in the words of its action: "knocked 3×", "held the button 4 s". */
function doneWords(last) {
  if (last.action === "knock") return `knocked ${last.knocked}×`;
  if (last.action === "hold") return `held the button ${last.hold_s} s`;
  return "button pressed";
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

function visionRate(status) {
  const fps = status.vision?.fps;
  return typeof fps === "number" ? ` (${fps.toFixed(0)} frames/s)` : "";
}

/** Why the arm moves slower or not at all, from the motion layer's last cycle; else null. */
export function motionWords(status) {
  const verdict = status.motion?.motion;
  if (verdict === "slow_vision") return `Vision is slow${visionRate(status)}: moving slowly`;
  return typeof verdict === "string" ? (MOTION_WORDS[verdict] ?? null) : null;
}

/** Distance from the camera to the target, else the sonar range; null when neither is known. */
export function distanceM(status) {
  const c = status.target?.camera_m;
  if (Array.isArray(c) && c.length === 3 && c.every(Number.isFinite)) return Math.hypot(...c);
  return null;
}

/** Short facts for the second status line, each one readable alone. */
export function details(status) {
  const out = [];
  const motion = motionWords(status);
  const paced = ["slow_vision", "waiting_for_vision"].includes(status.motion?.motion);
  const inHeadline =
    status.state === "jogging" ||
    saysPowerOff(status) ||
    (TASK_STATES.has(status.state) && paced && !status.task?.busy);
  if (motion && !inHeadline) out.push(motion);
  const target = distanceM(status);
  if (target !== null) out.push(`Target ${cm(target)} away`);
  else if (typeof status.range_m === "number") out.push(`Wall ${cm(status.range_m)} away`);
  const trouble = SONAR_TROUBLE[status.range_status];
  if (trouble && status.state !== "mapping") out.push(`Distance sensor: ${trouble}`);
  if (TASK_STATES.has(status.state)) {
    out.push(status.target?.tracking ? "Target tracked" : "Target not in sight");
  }
  const quality = status.map?.quality;
  if (quality) out.push(`Map ${MAP_WORDS[quality] ?? quality}`);
  const scale = status.scale;
  if (scale) {
    // The server calls the scale converged after vision.scale_min_samples sonar readings.
    const n = scale.samples ?? 0;
    out.push(scale.converged === true ? `Scale sure (${n} readings)` : `Scale measuring (${n} readings)`);
  }
  const contact = status.contact;
  if (contact) {
    if (typeof contact.force_n === "number") out.push(`Force ${contact.force_n.toFixed(1)} N`);
    else if (typeof contact.force === "number") out.push(`Force ${(contact.force * 100).toFixed(0)} %`);
    if (contact.contact) out.push("Touching");
  }
  for (const [device, health] of Object.entries(status.health ?? {})) {
    if (health && health.ok === false) out.push(`${device}: ${health.message || "not working"}`);
  }
  return out;
}
