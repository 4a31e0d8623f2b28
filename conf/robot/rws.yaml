# robot=rws: the ABB CRB 15000 over RWS 2.0 with a Zivid camera (robot/README.md).
# Connection settings come from the environment (BBRL_RWS_HOST, BBRL_RWS_USER,
# BBRL_RWS_PASSWORD, optional BBRL_RWS_PORT/SCHEME/VERIFY, BBRL_WORK_OBJECT): never commit them.
# live: false refuses every motion; go live on the command line: robot.driver.live=true
driver:
  _target_: robot.rws.RwsDriver
  live: false
  task: T_ROB1
  module: BBRL
  work_object: null          # path of the calibrated work object JSON (default: $BBRL_WORK_OBJECT)
  block_size_mm: 50.0        # the same as env.backend.safety.gripper.block_size_mm (tests/robot check it)
  tool_orientation: [0.7071068, 0.7071068, 0.0, 0.0]
  # Axis configuration (robot/README.md, "Axis configuration"): teach one target over the
  # construction space with the block at theta = 0 and copy its confdata and joint 6 here.
  confdata: [0, 0, 0, 0]     # [cf1, cf4, cf6, cfx] of that target
  joint6_at_zero_deg: 0.0    # its joint 6 (degrees); cf6 must be floor(joint6 / 90)
  joint6_limits_deg: [-270.0, 270.0]   # UNVERIFIED for the CRB 15000: check the product specification / MOC.cfg
  wrist_margin_deg: 10.0
  wrist_sign: 1              # +1: tool z along the flange z (the shipped tool data)
  via_z: 13.0                # block units: the via point; the same as env.backend.safety.via_z, the path swept
  command_timeout_s: 60.0
  poll_interval_s: 0.05
  request_timeout_s: 5.0
  base_box_mm: null          # e.g. [[100, 900], [-700, 700], [-50, 800]] for the cell
camera:
  _target_: robot.cameras.ZividCamera
  serial_number: null
  settings_path: null
  settle_s: 1.0              # wait after the retreat before capturing (a swaying structure blurs and moves)
# The cell's marker layout: measure the reference markers (ids 40-47, task frame, block units).
perception:
  _target_: robot.perception.Perception
  marker_size: 0.6
  # The camera's lens: an OpenCV calibration file (camera_matrix, distortion_coefficients) or the
  # file a Zivid writes (robot/README.md, "Camera intrinsics"). null treats frames as undistorted.
  intrinsics: null
  references: null           # null: robot.markers.DEFAULT_REFERENCES; else [[id, x, z, size], ...]
  min_references: 3
  ransac_px: 3.0
