# env=robot: the robot backend; pick the cell with robot=sim|dry_run|rws
name: robot
backend:
  _target_: robot.backend.RobotBackend
  driver: ${robot.driver}
  camera: ${robot.camera}
  perception: ${oc.select:robot.perception,null}   # null: the camera's marker layout, default settings
  safety:
    _target_: robot.safety.Safety
    approach_height: 1.0     # block units: straight approach path to the target
    max_approach_z: 12.0
    clearance_tol: 0.05
    # The path BBRL.mod commands: via point at via_z (the held block's centroid, block units) straight
    # above the approach point, straight MoveL down to it, straight MoveL to the target. The held
    # block and the gripper's outline sweep all of it (robot/safety.py); robot=rws moves with this via_z.
    via_z: 13.0
    # The gripper's outline in the task plane, per tool (robot/gripper.py), in mm: convex parts in the
    # tool frame (origin at the TCP = the held block's centroid on its front face, x and z along the
    # block's axes at theta = 0; a part turns with the block, by the wrist's turn). Give every part of
    # the tool that reaches into the layer of the blocks (between their front and back faces); a part
    # behind the layer cannot touch the structure. MEASURE THESE ON YOUR GRIPPER.
    # The shipped cell grips each block by its back face with the tool axis across the task plane
    # (tool_orientation in conf/robot/rws.yaml; BBRL.mod's tools), so flange and tool body stay behind
    # the layer and only the cup (a 30 mm bellows cup, inside both blocks' faces) reaches it.
    # A tool that reaches the layer from above (e.g. an L-shaped arm over the block) adds its parts:
    #   flange: [[-45, 40], [45, 40], [45, 70], [-45, 70]]   # 90 mm wide, 40-70 mm above the TCP
    # but such a tool turns under a block turned past 90 degrees: it cannot place an inverted trapezoid.
    gripper:
      _target_: robot.gripper.Gripper
      block_size_mm: 50.0     # the square block's side: the task frame's unit
      tools:
        square:
          cup: [[15.0, 0.0], [10.6, 10.6], [0.0, 15.0], [-10.6, 10.6], [-15.0, 0.0], [-10.6, -10.6], [0.0, -15.0], [10.6, -10.6]]
        trapezoid:
          cup: [[15.0, 0.0], [10.6, 10.6], [0.0, 15.0], [-10.6, 10.6], [-15.0, 0.0], [-10.6, -10.6], [0.0, -15.0], [10.6, -10.6]]
    move_threshold: 0.15     # a placed block that moved more than this: collapse
    turn_threshold_deg: 10.0
    check_stability: false   # collapse = a block moved; true adds tolerant RBE on the observation
    contact:
      _target_: bbrl.stability.ContactModel
      mu: ${env.physics.mu}
      side_mu: ${env.physics.side_mu}
      side_normal_z: ${env.physics.side_normal_z}
      tol: ${env.physics.tol}
      penetration: ${env.physics.penetration}
      clearance: ${env.physics.clearance}   # the workspace limits' tolerance
      angle_tol_deg: ${env.physics.angle_tol_deg}
      inset: 0.0             # the observed structure is judged by plain (tolerant) RBE, not the robust criterion
      min_margin: 0.0
      density: 1.0
  frames_dir: null           # e.g. ${hydra:runtime.output_dir}/frames
  max_pick_retries: 2
  first_marker_id: 0
  keep_frame: true
  reachability_mask: true    # drop unreachable placements before the policy chooses (false: only abort after)
  first_episode: 1           # the noise stream of the first episode: k replays episode k of a seeded run alone
                             # (tasks.names=[t07_twin_towers] env.backend.first_episode=7: t07 of tasks=all)
# Observed states are noisy (block units): a settled keystone wedged between its neighbours sits up
# to ~0.1 off its commanded pose, so the contact distance that finds the faces it rests on is 0.10;
# noise pushes neighbours into each other by up to ~0.05, so placements may overlap blocks by 0.06;
# obstacles keep 0.03 (t06's column stands 0.05 from its obstacle, t13's keystone 0.033). Measured
# on 20 closed-loop noisy draws of the known solutions: t04 10 -> 17, t09 7 -> 16 stand, against one
# tol of 0.03 (README, "Closed-loop results"; outputs/reference/closed_loop/README.md).
physics:
  tol: 0.10          # contact distance
  penetration: 0.06  # overlap allowed with a placed block
  clearance: 0.03    # separation kept from obstacles; reach past the workspace limits
  angle_tol_deg: 3.0
# Observed (noisy) states break the coincidences that merge placements of an exact state, so they
# have more feasible placements (t07 with 8 observed blocks: 164); a state with more still raises.
k_max: 256
