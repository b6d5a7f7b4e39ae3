# expect: CONFIG:16: drivers.arm.baudrate: Input should be a valid integer, unable to parse string as an integer (got 'fast')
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
drivers:
  arm:
    driver: dynamixel
    baudrate: fast
    joints:
      - {id: 1, offset_ticks: 2048, direction: 1}
      - {id: 2, offset_ticks: 2048, direction: 1}
      - {id: 3, offset_ticks: 2048, direction: 1}
      - {id: 4, offset_ticks: 2048, direction: 1}
      - {id: 5, offset_ticks: 2048, direction: 1}
