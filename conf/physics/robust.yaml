# @package env.physics
# physics=robust (the default): rigid-block equilibrium that excludes knife edges and
# near-zero mechanisms, chosen by measurement against the rigid-body engine (README,
# "Robust stability"; bbrl/stability/contact.py). physics=rbe is the paper's plain RBE.
name: robust
mu: 0.8              # Coulomb friction (the paper leaves it open; the group's earlier code used 0.8)
side_mu: 0.0         # friction on side faces: none (nothing squeezes blocks placed side by side)
side_normal_z: 0.55  # side contacts (side_mu = 0): |normal_z| below this, every face steeper than 57° (README: "The physics gap")
tol: 1.0e-3          # contact distance (block units; also penetration and clearance below when null): engine-settled
                     # blocks rest within the engine's collision slop (1e-4), so 1e-6 would miss their contacts
penetration: null    # overlap allowed with a placed block (null: tol)
clearance: null      # separation kept from obstacles, reach past the space bounds (null: tol)
angle_tol_deg: 1.0   # faces within this angle count as flush (settled noisy blocks lie flush to ~0.01°)
inset: 0.0           # shrink every contact segment at both ends (block units)
min_margin: 0.02     # must also stand under a horizontal acceleration of ±min_margin·g (README: "Robust stability")
offsets: [-1.0, -0.5, 0.0, 0.5, 1.0]   # shifts along a support face (bbrl/placements.py)
floor_step: 0.5      # floor grid x = -4.5, -4.0, ..., 4.5
