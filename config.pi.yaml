# wheelarm on a Raspberry Pi with real parts — a worked example.
#
# Copy it to /etc/wheelarm/config.yaml (the systemd unit in deploy/ reads that file), change
# what differs on your arm, then check every device with
#     wheelarm doctor --config /etc/wheelarm/config.yaml
# Sections left out here (vision, control, task, web) take the defaults documented in the
# default config.yaml. Pin numbers are BCM GPIO numbers; physical header pins in brackets.
#
# Wiring
#   Camera   Raspberry Pi Camera Module (v2 or 3) on the CSI camera connector, lens on the wrist
#            next to the finger. picamera2 comes from Raspberry Pi OS: sudo apt install
#            python3-picamera2 (and the venv made with --system-site-packages).
#   HC-SR04  VCC → 5 V [2], GND → GND [6], TRIG → GPIO23 [16], ECHO → GPIO24 [18] through a
#            divider: ECHO ─ 1 kΩ ─┬─ GPIO24, and ┴ 2 kΩ to GND (ECHO is 5 V, the Pi takes 3.3 V).
#   FSR      3.3 V [1] → FSR → node → 10 kΩ → GND; the node goes to MCP3008 CH0.
#   MCP3008  VDD, VREF → 3.3 V [17]; AGND, DGND → GND [25]; CLK → GPIO11/SCLK [23];
#            DOUT → GPIO9/MISO [21]; DIN → GPIO10/MOSI [19]; CS → GPIO8/CE0 [24].
#            Enable SPI once: sudo raspi-config nonint do_spi 0
#            (No ADC? An LM393 comparator on the FSR divider, output with a 10 kΩ pull-up to
#            3.3 V, into GPIO17 [11]: use the fsr_digital driver below instead.)
#   Servos   Dynamixel XL430-W250 ×5 on a U2D2 USB adapter with its 12 V power hub; ids 1–5
#            base to tip, 1 Mbit/s. Name the adapter by id (it survives replugging), and let
#            deploy/99-wheelarm-serial.rules set the FTDI latency timer to 1 ms (16 ms by default
#            makes every bus round trip 16 ms).

robot:
  # The arm's nominal kinematics: copy of the default arm (see config.yaml); measure yours.
  joints:
    - {a: 0.0,  alpha: 1.5707963, d: 0.10, theta_offset: 0.0, min: -2.6, max: 2.6, max_speed: 1.0, max_accel: 4.0}
    - {a: 0.35, alpha: 0.0,       d: 0.0,  theta_offset: 0.0, min: -0.5, max: 2.8, max_speed: 1.0, max_accel: 4.0}
    - {a: 0.32, alpha: 0.0,       d: 0.0,  theta_offset: 0.0, min: -2.9, max: 0.5, max_speed: 1.2, max_accel: 5.0}
    - {a: 0.0,  alpha: 1.5707963, d: 0.0,  theta_offset: 0.0, min: -2.0, max: 2.0, max_speed: 1.5, max_accel: 6.0}
    - {a: 0.06, alpha: 0.0,       d: 0.0,  theta_offset: 0.0, min: -1.6, max: 1.6, max_speed: 1.5, max_accel: 6.0}
  mounts:
    camera: {xyz: [0.0, 0.0, -0.03], rpy: [1.5707963, 0.0, 1.5707963]}
    finger: {xyz: [0.08, 0.0, 0.0],  rpy: [1.5707963, 0.0, 1.5707963]}
    sonar:  {xyz: [0.0, 0.03, -0.03], rpy: [1.5707963, 0.0, 1.5707963]}
  max_tip_speed_mps: 0.25
  joint_margin_rad: 0.1

drivers:
  camera:
    driver: picamera2      # Pi camera module (or: v4l2 for a USB webcam, video to replay a file)
    camera_num: 0          # first CSI camera
    width: 640             # image width (px); camera_model must match
    height: 480            # image height (px)
    fps: 30.0              # frame rate (frames/s)
    exposure_us: null      # fixed exposure (µs) against flicker under LED lights; null: auto
    analogue_gain: null    # fixed gain with exposure_us; null: 1.0
    rotate_180: false      # true when the camera is mounted upside down
    frame_timeout_s: 1.0   # no frame this long is a fault (s)
  range:
    driver: hcsr04
    trigger_pin: 23        # GPIO23 [16]
    echo_pin: 24           # GPIO24 [18], through the 1 k / 2 k divider
    max_distance_m: 4.0    # at or beyond: out_of_range (m)
    min_distance_m: 0.02   # below: out_of_range (m)
    stale_after_s: 0.25    # no measurement this long: stale (s)
    speed_of_sound_mps: 343.26   # 343 m/s at 20 °C (m/s)
  contact:
    driver: fsr_mcp3008
    channel: 0             # MCP3008 CH0
    spi_port: 0            # SPI0 (GPIO 9/10/11)
    spi_device: 0          # CE0 (GPIO8)
    max_voltage: 3.3       # VREF (V)
    zero_v: 0.0            # reading with nothing touching (V): read it with `wheelarm doctor`
    full_scale_v: 3.3      # reading that counts as force 1.0 (V)
    contact_on: 0.15       # normalised force where contact starts (-)
    contact_off: 0.08      # normalised force where contact ends (-); the gap is the hysteresis
    samples: 2             # conversions averaged per reading (-)
    force_table:           # volts → newtons, measured with a kitchen scale; null: no newtons
      input: volts
      points: [[0.0, 0.0], [0.5, 0.3], [1.2, 1.5], [2.0, 4.0], [2.6, 8.0], [3.0, 14.0]]
    # Comparator instead of the ADC:
    #   contact: {driver: fsr_digital, pin: 17, active_high: true, pull_up: null, bounce_s: 0.005}
  arm:
    driver: dynamixel      # or: feetech (STS/SCS bus servos, add protocol: sts|scs)
    port: /dev/serial/by-id/usb-FTDI_USB__-__Serial_Converter_FT00000000-if00-port0
    baudrate: 1000000      # bus speed (bit/s), as set in the servos
    timeout_s: 0.05        # wait for a servo's answer (s)
    retries: 1             # repeats of a request that got no answer (-)
    watchdog_s: 0.1        # servos stop by themselves after this long without a packet (s)
    operating_mode: position   # position (one turn, 0..4095) or extended_position
    max_lead_periods: 1.0  # goals lead the measured position by at most this many control periods' travel at the commanded speed: a stalled host moves the arm at most that far (-)
    reconnect_interval_s: 1.0  # retry a failed bus this often (s)
    torque_off_on_stop: false  # false: the servos hold the arm when wheelarm stops
    min_voltage_v: 11.0    # doctor warns below this supply voltage (V)
    max_voltage_v: 12.6    # doctor warns above this supply voltage (V)
    # One servo per robot joint, base to tip. offset_ticks: the servo's reading with the joint
    # at 0 rad; direction: +1 when the servo counts up as the joint angle grows. Measure both
    # with `wheelarm calibrate joints`; min_rad/max_rad narrow robot.joints limits if needed.
    joints:
      - {id: 1, offset_ticks: 2048, direction: 1}    # base yaw
      - {id: 2, offset_ticks: 2048, direction: 1}    # shoulder pitch
      - {id: 3, offset_ticks: 2048, direction: 1}    # elbow pitch
      - {id: 4, offset_ticks: 2048, direction: 1}    # wrist pitch
      - {id: 5, offset_ticks: 2048, direction: 1}    # wrist yaw

camera_model:
  # Placeholder for a Camera Module at 640×480: write yours with `wheelarm calibrate camera`.
  width: 640           # image width (px)
  height: 480          # image height (px)
  fx: 500.0            # focal length along x (px)
  fy: 500.0            # focal length along y (px)
  cx: 319.5            # principal point x (px)
  cy: 239.5            # principal point y (px)
  dist: [0.0, 0.0, 0.0, 0.0, 0.0]   # OpenCV distortion k1, k2, p1, p2, k3 (-)

web:
  host: 0.0.0.0            # listen on every interface: the phone joins the Pi's network
  port: 8080               # TCP port
  token: null              # pairing token; set WHEELARM_TOKEN in /etc/wheelarm/env instead
