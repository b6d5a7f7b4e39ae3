# expect: CONFIG:14: control.rate: unknown key (did you mean 'rate_hz'?) (got 50)
robot:
  joints:
    - {a: 0.0, alpha: 1.5707963, d: 0.10, min: -2.6, max: 2.6, max_speed: 1.0}
    - {a: 0.35, alpha: 0.0, d: 0.0, min: -0.5, max: 2.8, max_speed: 1.0}
    - {a: 0.32, alpha: 0.0, d: 0.0, min: -2.9, max: 0.5, max_speed: 1.2}
    - {a: 0.0, alpha: 1.5707963, d: 0.0, min: -2.0, max: 2.0, max_speed: 1.5}
    - {a: 0.06, alpha: 0.0, d: 0.0, min: -1.6, max: 1.6, max_speed: 1.5}
  mounts:
    camera: {xyz: [0.0, 0.0, -0.03], rpy: [1.5707963, 0.0, 1.5707963]}
    finger: {xyz: [0.08, 0.0, 0.0], rpy: [1.5707963, 0.0, 1.5707963]}
    sonar: {xyz: [0.0, 0.03, -0.03], rpy: [1.5707963, 0.0, 1.5707963]}
control:
  rate: 50
