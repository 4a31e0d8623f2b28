# python -m bbrl.deploy env=robot robot=sim|dry_run|rws policy=beam|checkpoint [checkpoint=PATH] tasks=all trials=N
defaults:
  - deploy_schema
  - physics: robust
  - engine: pymunk
  - env: robot
  - tasks: all
  - features: default
  - robot: sim
  - _self_

policy: beam
checkpoint: null
checkpoint_bf16: trained  # the trained network's precision: trained (as its run) | auto (bf16 only where the CPU has it
                         # natively) | true | false; on a CPU without native bf16 fp32 is ~3x faster per candidate (README Performance)
record: true
seed: 0
beam_width: 64
plan_tolerance: 0.1    # block units: the planner follows its plan while the next planned block has a feasible
                       # candidate this close in the observed state (placement noise: 0.025), else plans again
plan_angle_tolerance_deg: 5.0  # degrees: ... and turned by at most this much
plan_noise_draws: 10   # beam: closed-loop noisy engine replays at the paper's placement noise (bbrl/planners.py);
                       # a plan standing in fewer than plan_noise_fraction of them is replaced by one at most a
                       # block longer that does; 0: off
plan_noise_fraction: 0.9  # closed loop, seeds 0-2: 15/13/14 tasks at 0.8, 15/14/14 at 0.9 with slanted friction; 13/15/13 at 0.9 today (README)
plan_stored_fallback: true  # beam: from the empty assembly, when no searched plan passes that check, the
                       # benchmark task's stored solution is tried last (t11's hand-built lever); false: never
frames: true
progress: true         # a progress bar over the episodes when stderr is a terminal
device: cpu
trials: 1
max_steps: null

hydra:
  run:
    dir: outputs/deploy/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false
