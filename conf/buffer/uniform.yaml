# Uniform replay of compact transitions (bbrl/replay.py). 50 episodes x 15 tasks x 10 blocks = 7500:
# the paper protocol never overwrites a transition.
capacity: 7500
