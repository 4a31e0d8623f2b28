# @package _global_
# debug=smoke: 2 episodes on 2 tasks with a tiny net, for tests and CI (well under a minute).
debug:
  profile: smoke
tasks:
  kind: benchmark
  names: [t01_column, t13_keystone]
agent:
  widths: [4, 8]
  episodes: 2
  batch_size: 8
  n_policy_iter: 2
  n_optim_iter: 3
buffer:
  capacity: 200
logger:
  record: final
