# Uniform replay of compact transitions (bbrl/replay.py). 50 episodes x (14 tasks x 10 + 12) blocks = 7600, and as many
# again for the hindsight-relabelled episodes (each no longer than its original):
# the paper protocol never overwrites a transition.
capacity: 16000
priority_alpha: 0.0    # 0: every stored transition equally likely (Algorithm 1)
priority_beta: 0.0     # importance-weight exponent (weights are 1 with uniform draws)
priority_eps: 0.01     # added to each priority (Q units); unused with uniform draws
