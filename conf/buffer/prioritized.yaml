# Prioritised replay (bbrl/replay.py; Schaul et al. 2016, proportional): a transition is drawn with probability
# proportional to (|Q error| + eps)^alpha, a new one with the largest priority seen; importance weights (P_min/P)^beta.
capacity: 16000
priority_alpha: 0.6
priority_beta: 0.4
priority_eps: 0.01     # Q units: about a tenth of a block far from every target
