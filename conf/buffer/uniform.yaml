# Uniform replay of compact transitions (bbrl/replay.py). 50 episodes x (14 tasks x 10 + 12) blocks = 7600, and as many
# again for the hindsight-relabelled episodes (each no longer than its original):
# the paper protocol never overwrites a transition.
capacity: 16000
