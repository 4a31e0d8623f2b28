# env=sim: simulated placement, exact by default. Placement noise (block units / degrees):
#   env.backend.noise_xz=0.02 env.backend.noise_theta_deg=1.0 env.physics.tol=0.03 env.physics.angle_tol_deg=3
name: sim
backend:
  _target_: bbrl.backend.SimBackend
  noise_xz: 0.0
  noise_theta_deg: 0.0
  bias_xz: [0.0, 0.0]
  seed: ${seed}
physics:
  mu: 0.8              # Coulomb friction (paper leaves it open; the group's earlier code used 0.8)
  tol: 1.0e-6          # contact distance / allowed penetration / obstacle clearance, block units
  angle_tol_deg: 0.1   # faces within this angle count as flush
  offsets: [-1.0, -0.5, 0.0, 0.5, 1.0]   # shifts along a support face (bbrl/placements.py)
  floor_step: 0.5      # floor grid x = -4.5, -4.0, ..., 4.5
  contact_inset: 0.0   # > 0 shrinks contacts at both ends: rejects structures on the tipping limit
k_max: 160             # candidate slots; a state with more feasible placements raises, never truncates
