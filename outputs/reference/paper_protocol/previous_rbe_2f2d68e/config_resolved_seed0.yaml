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
  physics:
    mu: 0.8
    tol: 1.0e-06
    angle_tol_deg: 0.1
    offsets:
    - -1.0
    - -0.5
    - 0.0
    - 0.5
    - 1.0
    floor_step: 0.5
    contact_inset: 0.0
  k_max: 160
tasks:
  kind: benchmark
  names: null
  files: []
features:
  size: 64
  sigma: 2.0
  cost: 1.0
  target_radius_px: 1
  target_channel: field
agent:
  widths:
  - 8
  - 16
  - 32
  - 64
  residual: true
  gamma: 0.9
  lr: 0.0005
  batch_size: 32
  episodes: 50
  n_policy_iter: 2
  n_optim_iter: 100
  working_set: 256
  target_eval: online
  q_loss_weight: 0.01
  n_step: 5
  epsilon_start: 0.5
  epsilon_end: 0.05
  epsilon_decay_episodes: 25
  bf16: true
  grad_clip: 10.0
  candidate_chunk: 256
buffer:
  capacity: 7500
logger:
  backend: csv
  record: final
  record_every: 10
  progress: true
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
    settle: true
    collapse: true
    tol: 0.03
    angle_tol_deg: 3.0
  camera:
    _target_: robot.cameras.SyntheticCamera
    width: 1280
    height: 960
    focal_px: 1400.0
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
seed: 0
device: cpu
resume: null
stop_after_episode: null
