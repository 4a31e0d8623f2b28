# python -m bbrl.evaluate policy=random|greedy|beam|checkpoint [checkpoint=PATH] tasks=all [record=true]
defaults:
  - eval_schema
  - env: sim
  - tasks: all
  - optional robot: sim
  - _self_

policy: beam
checkpoint: null
record: false
seed: 0
beam_width: 128
device: cpu
trials: 1
max_steps: null
features:
  size: 64
  sigma: 1.5
  cost: 0.8
  target_radius_px: 1

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false
