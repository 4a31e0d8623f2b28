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
  block_size_mm: 50.0
  tool_orientation: [0.7071068, 0.7071068, 0.0, 0.0]
  confdata: [0, 0, 0, 0]
  command_timeout_s: 60.0
  poll_interval_s: 0.05
  request_timeout_s: 5.0
  base_box_mm: null          # e.g. [[100, 900], [-700, 700], [-50, 800]] for the cell
camera:
  _target_: robot.cameras.ZividCamera
  serial_number: null
  settings_path: null
# The cell's marker layout: measure the reference markers (ids 40-47, task frame, block units).
perception:
  _target_: robot.perception.Perception
  marker_size: 0.6
  references: null           # null: robot.markers.DEFAULT_REFERENCES; else [[id, x, z, size], ...]
  min_references: 3
  ransac_px: 3.0
