# env=sim: simulated placement, exact by default. Placement noise (block units / degrees):
#   env.backend.noise_xz=0.025 env.backend.noise_theta_deg=1.0
# Physics (contact model, action set) comes from the physics group: physics=robust (default) | rbe.
name: sim
backend:
  _target_: bbrl.backend.SimBackend
  noise_xz: 0.0
  noise_theta_deg: 0.0
  bias_xz: [0.0, 0.0]
  seed: ${seed}
  engine: ${engine}        # noisy placements settle in the rigid-body engine (conf/engine/)
  settle_exact: false      # true: exact placements go through the engine too (slower; a fall is a collapse)
k_max: 160             # candidate slots; a state with more feasible placements raises, never truncates
