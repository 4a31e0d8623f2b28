# python -m bbrl.train env=sim tasks=all   (the paper protocol: Algorithm 1, 50 episodes, 15 tasks)
# Ablations:  python -m bbrl.train -m seed=0,1,2 agent.gamma=0.8,0.9 hydra/launcher=joblib
defaults:
  - train_schema
  - physics: robust
  - engine: pymunk
  - env: sim
  - tasks: all
  - features: default
  - agent: sf_dqn
  - buffer: uniform
  - logger: csv
  - debug: none
  - optional robot: sim
  - _self_

seed: 0
device: cpu            # cuda when asked
torch_threads: null    # intra-op threads (null: torch's default); 1 when several runs share the cores
resume: null           # resume=RUN_DIR continues a stopped or killed run from its last checkpoint
stop_after_episode: null

hydra:
  run:
    dir: outputs/train/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    chdir: false
