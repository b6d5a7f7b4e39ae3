// Status in plain words: what the arm is doing, how far the target is, how sure the vision is.

export const TASK_STATES = new Set(["selecting", "mapping", "approaching", "pressing", "retracting"]);

const STATE_WORDS = {
  idle: "Ready: tap the button to press.",
  jogging: "Moving the camera.",
  selecting: "Locking on to the button…",
  mapping: "Measuring the wall…",
  approaching: "Moving to the button…",
  pressing: "Pressing the button…",
  retracting: "Moving the arm back…",
  done: "Done.",
  aborted: "Gave up on the press.",
  stopped: "Stopped. Tap a button to go on.",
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
  waiting_for_vision: "Waiting for the camera's view of the button",
};

const SONAR_WORDS = {
  no_echo: "Distance sensor: no echo",
  out_of_range: "Distance sensor: out of range",
  stale: "Distance sensor: no new readings",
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
    if (status.state === "done") text = `Done: button pressed${took}.`;
    else text = `Gave up on the press${last.reason ? `: ${last.reason}` : ""}.`;
  }
  if (status.state === "fault" && status.fault) text = `Problem: ${status.fault}. The arm is halted.`;
  // An approach that waits for (or is slowed by) the vision is not simply "moving".
  const verdict = status.motion?.motion;
  if (status.state === "approaching" && verdict === "waiting_for_vision") {
    text = "Waiting for the camera's view of the button…";
  } else if (status.state === "approaching" && verdict === "slow_vision") {
    text = `Moving slowly to the button: the vision is slow${visionRate(status)}…`;
  }
  const backoff = status.motion?.mode === "backoff" ? status.motion.backoff : null;
  if (backoff) text = `Problem: ${backoff}. Backing the finger off…`;
  // While jogging, what limits the motion is the news: "Moving the camera" would be false.
  const motion = motionWords(status);
  if (status.state === "jogging" && motion) text = `${motion}.`;
  if (saysPowerOff(status)) text = "The arm is off: tap “Arm” to switch it on.";
  return text;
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
    status.state === "jogging" || saysPowerOff(status) || (status.state === "approaching" && paced);
  if (motion && !inHeadline) out.push(motion);
  const target = distanceM(status);
  if (target !== null) out.push(`Target ${cm(target)} away`);
  else if (typeof status.range_m === "number") out.push(`Wall ${cm(status.range_m)} away`);
  const sonar = SONAR_WORDS[status.range_status];
  if (sonar) out.push(sonar);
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
