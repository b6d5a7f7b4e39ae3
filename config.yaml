# wheelarm default configuration — runs every driver in the simulator.
#
# Every option is listed with its default. Units are SI: metres (m), radians (rad), seconds (s),
# newtons (N). Unknown keys are errors. Override any key on the command line with
#   wheelarm run --set dotted.path=VALUE        (VALUE is parsed as YAML, e.g. --set sim.seed=7)

robot:
  # Nominal kinematics in standard (distal) Denavit–Hartenberg form, base to tip:
  #   T_i = Rz(theta_i + theta_offset) · Tz(d) · Tx(a) · Rx(alpha)
  # a, d: m; alpha, theta_offset, min, max: rad; max_speed: rad/s; max_accel: rad/s^2.
  # The default arm: base yaw, shoulder pitch, elbow pitch, wrist pitch, wrist yaw; the tool
  # points along the last link, so the finger can press perpendicular to a wall.
  joints:
    - {a: 0.0,  alpha: 1.5707963, d: 0.10, theta_offset: 0.0, min: -2.6, max: 2.6, max_speed: 1.0, max_accel: 4.0}
    - {a: 0.35, alpha: 0.0,       d: 0.0,  theta_offset: 0.0, min: -0.5, max: 2.8, max_speed: 1.0, max_accel: 4.0}
    - {a: 0.32, alpha: 0.0,       d: 0.0,  theta_offset: 0.0, min: -2.9, max: 0.5, max_speed: 1.2, max_accel: 5.0}
    - {a: 0.0,  alpha: 1.5707963, d: 0.0,  theta_offset: 0.0, min: -2.0, max: 2.0, max_speed: 1.5, max_accel: 6.0}
    - {a: 0.06, alpha: 0.0,       d: 0.0,  theta_offset: 0.0, min: -1.6, max: 1.6, max_speed: 1.5, max_accel: 6.0}
  # Pose of each tool frame in the last DH frame ("flange"): xyz in m, rpy in rad with
  # R = Rz(yaw) · Ry(pitch) · Rx(roll). The flange x axis points along the tool, z down.
  mounts:
    camera: {xyz: [0.0, 0.0, -0.03], rpy: [1.5707963, 0.0, 1.5707963]}   # optical axis = flange x
    finger: {xyz: [0.08, 0.0, 0.0],  rpy: [1.5707963, 0.0, 1.5707963]}   # 8 cm ahead, 3 cm below the lens
    sonar:  {xyz: [0.0, 0.03, -0.03], rpy: [1.5707963, 0.0, 1.5707963]}  # 3 cm right of the lens, same axis
  max_tip_speed_mps: 0.25   # finger tip Cartesian speed limit (m/s); ISO 10218 reduced speed
  joint_margin_rad: 0.1     # motion slows to a stop this far inside every joint limit (rad)

drivers:
  # Each device: `driver:` is the plugin name (see `wheelarm drivers`); other keys are that
  # driver's own options. `sim` drivers share one simulated world (section `sim`).
  camera: {driver: sim}
  range: {driver: sim}
  contact: {driver: sim}
  arm: {driver: sim}

camera_model:
  # Nominal pinhole model the pipeline uses (write yours with `wheelarm calibrate camera`).
  width: 640           # image width (px)
  height: 480          # image height (px)
  fx: 500.0            # focal length along x (px)
  fy: 500.0            # focal length along y (px)
  cx: 319.5            # principal point x (px)
  cy: 239.5            # principal point y (px)
  dist: [0.0, 0.0, 0.0, 0.0, 0.0]   # OpenCV distortion k1, k2, p1, p2, k3 (-)

vision:
  roi_size_px: 96          # side of the template square around the touched point (px)
  search_window_px: 200    # side of the window searched for the target each frame (px)
  ratio_test: 0.75         # Lowe's ratio test for FLANN matches (-)
  min_inliers: 8           # homography inliers needed to call the target tracked (-)
  snap_radius_px: 30.0     # a tap this close to a button-like blob snaps to its centre; the
                           # least reach a client may ask for (px)
  sonar_sigma_m: 0.003     # sonar noise used by the scale estimate, eq. 4 (m)
  visual_sigma: 0.01       # map depth noise used by the scale estimate, eq. 4 (map units)
  scale_min_samples: 8     # sonar/map pairs before the scale counts as converged (-)
  max_incidence_deg: 20.0  # sonar samples at a more oblique angle to the plane are dropped (deg)
  ransac_reproj_px: 2.0    # template-to-frame homography RANSAC inlier threshold (px)
  sonar_cone_deg: 15.0     # full beam angle of the sonar; echoes come from inside this cone (deg)
  max_range_jump_m: 0.03   # a sonar change disagreeing with the map's change by more is a jump (m)
  scale_gate_rel: 0.1      # pairs whose own λ is farther than this fraction from the median drop (-)
  plane_inlier_rel: 0.01   # plane RANSAC inlier distance as a fraction of the points' depth (-)
  min_plane_points: 12     # map points needed around the ROI to fit the target plane (-)
  layer_radius_px: 12.0    # map points this near the target define its own surface (a cap proud of the plate); 0 = off (px)
  sift_max_side_px: 200    # SIFT runs on the search window (and the template) shrunk to at most this side; bounds its cost (px)
  redetect_scale: 0.7      # the full-frame re-detection after a loss searches the frame resampled by this; 0.7 costs half of full size (-)
  max_keyframes: 15        # the mapper keeps at most this many keyframes (-)
  max_map_points: 3000     # ... and at most this many points, those the newest keyframe sees and the best observed first (-)
  ptam:                    # the PTAM-style mapper (map units: arbitrary until the sonar scale)
    init_corners: 500              # corners followed from the first frame during initialisation (-)
    init_corner_spacing_px: 10.0   # minimum distance between those corners (px)
    corner_quality: 0.05           # Shi-Tomasi corners weaker than this fraction of the strongest in their 1/8 x 1/6 image cell are ignored (-)
    init_fb_max_px: 1.0            # LK forward-backward error above which a corner is dropped (px)
    init_min_disparity_px: 15.0    # median rotation-compensated disparity before trying to initialise (px)
    init_ransac_px: 2.0            # homography MAGSAC inlier threshold (px)
    init_min_inliers: 60           # homography inliers and triangulated points the first map needs (-)
    init_min_inlier_ratio: 0.7     # share of tracked corners that must fit the homography (-)
    init_min_parallax_deg: 1.0     # median triangulation angle the two views must have (deg)
    init_max_prior_rotation_deg: 3.0   # the chosen solution may differ this much from the arm's rotation (deg)
    init_max_prior_direction_deg: 25.0 # ... and this much from the arm's translation direction (deg)
    init_max_rms_px: 1.5           # two-view reprojection RMS after bundle adjustment (px)
    init_depth: 1.0                # mean depth of the first map's points: sets the map's unit (map units)
    track_points: 200              # at most this many map points are measured per frame; LK cost grows with it (-)
    lk_window_px: 11               # LK window side, odd; its area is the cost per point (px)
    lk_levels: 2                   # LK pyramid levels above full resolution; the arm's motion prior leaves only a few pixels to find (-)
    lk_max_error: 20.0             # mean absolute patch difference above which LK failed (grey levels)
    inlier_px: 3.0                 # reprojection error below which a point counts as found (px)
    good_ratio: 0.5                # found/attempted at or above this (and min_good_points) is GOOD (-)
    lost_ratio: 0.25               # found/attempted below this with fewer than min_good_points found, or fewer than min_points, is LOST (-)
    min_good_points: 40            # found points GOOD needs; this many keep an occluded view DODGY, not LOST (-)
    min_points: 15                 # fewer found points than this is LOST (-)
    lost_frames: 3                 # consecutive LOST frames before relocalisation starts (-)
    keyframe_min_frames: 20        # frames since the last keyframe before another (-)
    keyframe_min_baseline: 0.1     # distance to the nearest keyframe over the scene depth for a new one (-)
    new_points_per_keyframe: 200   # new corners tried (triangulated) per keyframe (-)
    ba_iterations: 15              # local bundle adjustment iterations per keyframe (-)
    global_ba_iterations: 30       # global bundle adjustment iterations when idle; 0 turns it off (-)
    ba_huber_px: 2.0               # bundle adjustment residuals above this are down-weighted (px)
    velocity_decay: 0.9            # without an arm prior, the constant-velocity guess decays by this per frame (-)
    stale_s: 0.5                   # no new frame for this long counts as LOST (s)

control:
  rate_hz: 50.0                 # PBVS loop and servo writer rate, 50..500 (Hz)
  command_timeout_s: 0.1        # a twist older than this halts the arm (s)
  target_timeout_s: 0.3         # a vision target older than this (since its frame was captured) halts a PBVS approach; targets are carried to now through the arm's motion, so this bounds how long the arm moves on its kinematics alone (s)
  slow_vision_timeout_s: 1.0    # a slow computer's vision delivers targets late: the approach waits for targets up to this old (never less than target_timeout_s; 1.5x the measured delay) and slows instead of halting (s)
  blind_travel_m: 0.04          # the approach's speed is capped so that the finger moves at most this far during one measured vision delay (capture to next target) (m)
  jog_timeout_s: 0.3            # deadman: a jog command moves the arm at most this long (s)
  jog_linear_speed_mps: 0.05    # full-deflection joystick translation speed (m/s)
  jog_angular_speed_rps: 0.4    # full-deflection joystick rotation speed (rad/s)
  kp: 1.5                       # PBVS proportional gain (1/s)
  ki: 0.1                       # PBVS integral gain (1/s^2)
  kd: 0.05                      # PBVS derivative gain (-)
  orientation_gain: 1.0         # gain aligning the optical axis with the panel normal (1/s)
  singularity_slowdown: 17.0    # Jacobian condition number where motion starts to slow (-)
  singularity_halt: 30.0        # condition number where motion halts (-)
  min_approach_speed_mps: 0.005 # the PBVS tail never crawls slower than this (m/s)
  converged_m: 0.0005           # position error counted as arrived (m)
  converged_rad: 0.01           # optical-axis error counted as arrived (rad)
  integral_limit_mps: 0.005     # anti-windup: the PID integral term adds at most this speed (m/s)
  integral_zone_m: 0.01         # the PID integrates only this close to the goal (m)
  derivative_filter_s: 0.05     # time constant of the PID derivative's low-pass filter (s)
  start_blend_rate: 4.0         # continuous start: initial velocity mismatch decays as exp(-rate·t) (1/s)
  angular_weight_m: 0.2         # length turning rotation rates into speeds for the Jacobian's condition number (m)
  speed_headroom: 0.1           # fraction of robot.max_tip_speed_mps held back for model error and servo lag (-)
  backoff_m: 0.01               # a force at or above task.max_force_n (or the sensor's full scale), in any mode, backs the finger off this far along its axis, then it holds in fault (m)
  backoff_speed_mps: 0.03       # speed of that back-off (m/s)

task:
  standoff_m: 0.05          # finger-to-button distance before the guarded press (m)
  press_speed_mps: 0.02     # guarded straight press speed along the panel normal (m/s)
  push_speed_mps: 0.01      # ... and after the first touch: a gentler push, and half the travel the servos coast on if the host stalls then (m/s)
  contact_search_m: 0.004   # abort when no contact this far past where the button should be; at most press_travel_m, since with a dead sensor this is about how far the finger goes past the surface (the vision's depth error and the arm's model error over the stroke come on top) (m)
  press_travel_m: 0.005     # after the first touch, push at most this much further to reach press_force_n (m)
  press_force_n: 3.0        # stop pushing at this force (N)
  max_force_n: 8.0          # absolute force limit: above it the arm backs off and aborts (N)
  hold_s: 0.3               # hold at press force (s)
  lost_timeout_s: 2.0       # after losing the target, try to find it this long, then abort (s)
  on_client_disconnect: continue   # a task goes on (continue) or halts (stop) if the GUI drops

web:
  host: 0.0.0.0            # address to listen on
  port: 8080               # TCP port
  token: null              # pairing token; WHEELARM_TOKEN overrides; null = random at start
  stream_fps: 15.0         # WebSocket image rate per client; /stream.mjpg sends every new frame, newest only (frames/s)
  jpeg_quality: 80         # JPEG quality of the stream (10-100)
  max_message_bytes: 4096  # WebSocket messages above this size are refused (bytes)
  max_messages_per_s: 60.0 # WebSocket messages above this rate are refused (1/s)
  allowed_origins: []      # extra WebSocket Origin values accepted besides the page's own

sim:
  seed: 1                  # world seed: panel, textures, model errors, noise (-)
  clock: realtime          # realtime (interactive) or lockstep (tests, benchmarks)
  world: null              # Unix socket of a world process (python -m wheelarm_sim.world_server) to use instead of an in-process world; realtime only
  camera_fps: 30.0         # simulated camera frame rate (frames/s)
  sonar_hz: 16.0           # simulated HC-SR04 measurement rate (Hz)
  sonar_noise_m: 0.003     # sonar range noise std (m)
  sonar_cone_deg: 15.0     # sonar beam full cone angle (deg)
  image_noise: 2.0         # camera sensor noise std (grey levels)
  servo_lag_s: 0.05        # servo first-order time constant (s)
  servo_watchdog_s: 0.06   # the servos stop by themselves this long after the last velocity command, as a real bus watchdog does (s)
  backlash_rad: 0.002      # gear backlash per joint (rad)
  encoder_ticks_per_rev: 4096   # encoder resolution (ticks/rev)
  button_actuation_n: 2.0  # force that registers a button press (N)
  button_travel_m: 0.002   # button travel before it bottoms out (m)
  contact_stiffness_npm: 2000.0  # finger tip spring stiffness (N/m)
  fsr_full_scale_n: 10.0   # FSR force giving a normalised reading of 1 (N)
  fsr_noise: 0.003         # FSR reading noise std while loaded (normalised 0..1; unloaded reads 0)
  fsr_contact_on_n: 0.3    # contact flag sets above this force (N)
  fsr_contact_off_n: 0.15  # contact flag clears below this force (N)
  sonar_max_incidence_deg: 35.0  # no echo when the beam edge nearest the wall normal is more oblique (deg)
  start_joints_rad: [0.0, 1.755, -2.41, 0.655, 0.0]  # arm pose at start, encoder angles (rad)
  place_joints_rad: null     # start the arm here instead, the scene still laid out in front of start_joints_rad (benchmarks); null: start_joints_rad
  built_finger_xyz: null     # the finger mount the simulated arm is built to (null: robot.mounts.finger); the start-up calibration keeps the drawing's here
  physics_dt_s: 0.002      # physics substep; servo, contact and presses integrate at this step (s)
  scene: elevator          # elevator (textured panel on a wall), test_pattern (flat, high contrast), door (a wooden door with frame and handle, no buttons: for knocking), or photo (a photo of a real panel: sim.photo)
  panel: classic           # elevator panels: classic (4-12 distinct buttons; the benchmarks' seeds), dense (grids of 20-50 look-alike buttons, stainless, brass or black, with glare), or any (the seed picks, half of them dense; the classic ones unchanged)
  motion_blur: false       # blur each frame along the camera motion during the exposure
  render_finger: false     # draw the finger (dark rod, white marker ball on the tip) into the image, as the real camera sees it; `wheelarm calibrate finger` needs it
  exposure_s: 0.01         # exposure time used for motion blur (s)
  calibrate_finger: true   # `wheelarm run` measures the simulated finger at start, as `wheelarm calibrate finger` does a real one (about a second); false: the configured mount, as on an arm never calibrated
  photo:                   # scene photo: a photo of a real panel on the wall, its annotated buttons pressable
    image: null            # JPEG or PNG of the panel, cropped to it (path from the working directory)
    buttons: null          # button boxes in photo pixels: Pascal VOC XML (.xml), or JSON (.json) [{"label": "3", "box": [xmin, ymin, xmax, ymax]}]; ids in the file's order
    button_diameter_m: 0.025  # the photo is scaled so that its buttons are this wide on average (m)
  errors:                  # how far the true arm and camera differ from the nominal model
    link_length_m: 0.002   # std of DH a and d errors (m)
    joint_offset_rad: 0.01 # std of encoder zero errors (rad)
    camera_mount_m: 0.001  # std of camera mount translation error left after hand-eye calibration (m)
    camera_mount_rad: 0.005 # std of camera mount rotation error left after calibration (rad)
    focal_rel: 0.01        # relative std of true focal lengths (-)
    principal_px: 3.0      # std of the true principal point (px)
    distortion: 0.02       # std of true k1 and k2 (-)
    finger_mount_m: 0.001  # std of finger tip mount translation error (m)
    sonar_mount_m: 0.001   # std of sonar mount translation error (m)
    sonar_mount_rad: 0.005 # std of sonar mount rotation error (rad)
  faults:
    sonar_dropout_rate: 0.02   # fraction of sonar readings with no echo (-)
    sonar_outlier_rate: 0.01   # fraction of sonar readings that are wild outliers (-)
    camera_drop_rate: 0.0      # fraction of camera frames lost (gaps in seq) (-)
