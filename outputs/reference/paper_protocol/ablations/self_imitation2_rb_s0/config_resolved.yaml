env:
  name: sim
  backend:
    _target_: bbrl.backend.SimBackend
    noise_xz: 0.0
    noise_theta_deg: 0.0
    bias_xz:
    - 0.0
    - 0.0
    seed: 0
    engine:
      _target_: bbrl.world.EngineSettings
      mu: 0.8
      gravity: 196.2
      timestep_s: 0.001
      iterations: 100
      collision_slop: 0.0001
      settle_s: 1.5
      min_settle_s: 0.1
      rest_speed: 0.001
      release: quasi_static
      move_tol: 0.15
      turn_tol_deg: 10.0
      max_speed: 500.0
    settle_exact: false
  physics:
    name: robust
    mu: 0.8
    side_mu: 0.0
    side_normal_z: 0.55
    tol: 0.001
    penetration: null
    clearance: null
    angle_tol_deg: 1.0
    inset: 0.0
    min_margin: 0.02
    offsets:
    - -1.0
    - -0.5
    - 0.0
    - 0.5
    - 1.0
    floor_step: 0.5
  k_max: 160
tasks:
  kind: benchmark
  names: null
  files: []
  transform: none
features:
  size: 64
  sigma: 2.0
  cost: 1.0
  target_radius_px: 1
  target_channel: field
  reach_bonus: 8.0
  reach_at: block
agent:
  widths:
  - 8
  - 16
  - 32
  - 64
  residual: true
  reach_support_radius: 0.0
  gamma: 0.9
  lr: 0.0005
  lr_end: 5.0e-05
  batch_size: 32
  episodes: 50
  n_policy_iter: 2
  n_optim_iter: 75
  working_set: 768
  target_eval: online
  q_loss_weight: 0.0
  reach_count_weight: 0.0
  n_step: 5
  dead_end_cost: false
  epsilon_start: 0.5
  epsilon_end: 0.05
  epsilon_decay_episodes: 25
  hindsight: true
  store_greedy: false
  restarts: 0
  restart_keep: 4
  guided_width: 8
  solution_replays: 2
  demo_episodes: 0
  return_bound: true
  bf16: auto
  grad_clip: 10.0
  candidate_chunk: 256
buffer:
  capacity: 30000
  priority_alpha: 0.0
  priority_beta: 0.0
  priority_eps: 0.01
logger:
  backend: csv
  record: final
  record_every: 10
  progress: false
debug:
  profile: none
robot:
  driver:
    _target_: robot.drivers.SimDriver
    noise_xz: 0.01
    noise_theta_deg: 0.5
    bias_xz:
    - 0.0
    - 0.0
    bias_theta_deg: 0.0
    pick_failure_prob: 0.0
    seed: 0
    engine:
      _target_: bbrl.world.EngineSettings
      mu: 0.8
      gravity: 196.2
      timestep_s: 0.001
      iterations: 100
      collision_slop: 0.0001
      settle_s: 1.5
      min_settle_s: 0.1
      rest_speed: 0.001
      release: quasi_static
      move_tol: 0.15
      turn_tol_deg: 10.0
      max_speed: 500.0
  camera:
    _target_: robot.cameras.SyntheticCamera
    width: 1280
    height: 960
    focal_px: 1400.0
    k1: 0.0
    k2: 0.0
    p1: 0.0
    p2: 0.0
    k3: 0.0
    face_depth: 0.0
    face_depth_sigma: 0.0
    settle_s: 0.0
    position:
    - 1.0
    - -20.0
    - 6.0
    look_at:
    - 0.0
    - 0.0
    - 4.5
    roll_deg: 1.0
    blur_sigma_px: 0.8
    noise_sigma: 3.0
    miss_prob: 0.0
    marker_size: 0.6
    seed: 1
engine:
  _target_: bbrl.world.EngineSettings
  mu: 0.8
  gravity: 196.2
  timestep_s: 0.001
  iterations: 100
  collision_slop: 0.0001
  settle_s: 1.5
  min_settle_s: 0.1
  rest_speed: 0.001
  release: quasi_static
  move_tol: 0.15
  turn_tol_deg: 10.0
  max_speed: 500.0
seed: 0
device: cpu
torch_threads: 1
resume: null
stop_after_episode: null
