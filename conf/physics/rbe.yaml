# @package env.physics
# physics=rbe: the paper's plain rigid-block equilibrium (a paper-literal ablation). It counts
# a block whose centroid lies exactly over its support's edge as stable.
name: rbe
mu: 0.8
side_mu: 0.8        # as mu: the paper's RBE
side_normal_z: 0.05  # which contacts get side_mu (no effect while side_mu = mu)
tol: 1.0e-3          # as physics=robust: tolerances are not what the ablation changes
penetration: null    # overlap allowed with a placed block (null: tol)
clearance: null      # separation kept from obstacles, reach past the space bounds (null: tol)
angle_tol_deg: 1.0
inset: 0.0
min_margin: 0.0
offsets: [-1.0, -0.5, 0.0, 0.5, 1.0]
floor_step: 0.5
