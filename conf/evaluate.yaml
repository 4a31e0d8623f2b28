# python -m bbrl.evaluate policy=random|greedy|beam|checkpoint [checkpoint=PATH] tasks=all [record=true]
defaults:
  - eval_schema
  - physics: robust
  - engine: pymunk
  - env: sim
  - tasks: all
  - features: default
  - optional robot: sim
  - _self_

policy: beam
checkpoint: null
checkpoint_bf16: trained  # the trained network's precision: trained (as its run) | auto (bf16 only where the CPU has it
                         # natively) | true | false; on a CPU without native bf16 fp32 is ~3x faster per candidate (README Performance)
record: false
seed: 0
beam_width: 128
plan_tolerance: 1.0e-4  # block units: the beam planner plans again when an observed block is farther from its plan
plan_angle_tolerance_deg: 0.01  # degrees; a block turned by more makes the planner plan again
plan_noise_draws: 0    # beam: noisy engine replays a plan must survive (0: exact placement, as this world places)
plan_noise_fraction: 0.9  # beam: ... the fraction of them a plan must stand in (unused at 0 draws; as conf/deploy.yaml)
plan_stored_fallback: true  # beam: the stored solution as the last resort after that check (never used at 0 draws)
progress: true         # a progress bar over the episodes when stderr is a terminal
device: cpu
trials: 1
max_steps: null

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false
