# The image features of paper §4.2 (bbrl/features.py): d x d images over the construction space.
size: 64               # d
sigma: 2.0             # Gaussian width of the target field (block units); reasoning in bbrl/features.py
cost: 1.0              # the constant C subtracted from it: no block earns more than 0 from the field
reach_bonus: 8.0       # B: reward per target newly reached (phi's reach channel); chosen by python -m bbrl.objective
target_radius_px: 1    # half-width of the target marks (target_channel=marks only)
target_channel: field  # xi's target channel: the smooth field G, or marks (3x3 squares)
reach_at: block        # phi's reach channel: spread over the reaching block (block), or on its 4 pixels
                       # nearest the target it reaches (target: Psi's reach mass gathers at the targets; measured no better, README)
