# Successor-feature DQN (Algorithm 1). Paper values: episodes (M) 50, gamma 0.9, lr 5e-4.
widths: [8, 16, 32, 64]     # U-Net encoder widths (4 levels, 3 poolings); reasoning in the README
residual: true              # Psi = phi(A) + U-Net output: the network learns only the future part
reach_support_radius: 0.0   # > 0: the future reach is predicted only within this many block units of a target (bbrl/nets.py)
gamma: 0.9
lr: 5.0e-4
lr_end: 5.0e-5              # learning rate of the last episode, linear from lr (5e-4: constant, the paper); README
batch_size: 32              # B
episodes: 50                # M
n_policy_iter: 2            # target-network updates per episode
n_optim_iter: 75            # Adam steps per policy iteration (75 x B = 2400 draws from a working set of 768: ~3 per transition)
working_set: 768            # per policy iteration: minibatches from this many uniformly drawn transitions, A' computed once (0: per batch); 256 before session h (README)
target_eval: online         # Psi(S', A') by the online network (Algorithm 1) or "target" (DQN)
reach_count_weight: 0.0     # + weight * (error of the discounted number of targets reached)^2 (not in the paper; bbrl/loss.py)
q_loss_weight: 0.0          # + weight * <Psi - Y, w>^2 (not in the paper). 0: with B = 8 the term made the reach channel a uniform Q offset (README)
n_step: 5                   # bootstrap n steps ahead (1: Algorithm 1's one-step target)
dead_end_cost: false        # true: a dead end costs the unused block budget, like running out of blocks
epsilon_start: 0.5          # epsilon-greedy data collection (0: greedy rollouts, as Algorithm 1 prints)
epsilon_end: 0.05
epsilon_decay_episodes: 25  # linear decay; the solved-task curve always comes from greedy episodes
store_greedy: false         # true: also store the greedy pass's transitions (and their hindsight copies); not in the paper
restarts: 0                 # > 0: this many extra rollouts per episode for each task the last greedy pass failed, restarted from a prefix of one of its best trajectories so far (bbrl/archive.py; with 2, use buffer.capacity=24000); not in the paper; README
restart_keep: 4             # best distinct trajectories kept per task for the restarts
guided_width: 0             # > 0: every task the last greedy pass failed also gets a beam search of this width scored by the learned Q (return so far + discounted Q), its plan stored as off-policy data; not in the paper (bbrl/guided_search.py)
solution_replays: 0         # > 0: every task the last greedy pass failed, once a rollout of this run solved it standing in the engine, gets its best such solution stored again this many times per episode as off-policy data (self-imitation); with guided_width > 0 only tasks without one are searched; not in the paper (README)
demo_episodes: 0            # > 0: each of the first N episodes also stores every task's stored solution (known_solutions.json) as off-policy data; a labelled diagnostic variant, not the method (bbrl/demonstration.py)
hindsight: true             # also store each failed rollout relabelled as the solution of the targets it reached (bbrl/hindsight.py)
return_bound: false         # true: target = max(bootstrap, the episode's own return) by <., w> (bbrl/loss.py); measured no better on its own, the step that mattered with agent.solution_replays (README)
bf16: auto                  # auto: bf16 autocast where the CPU computes bf16 natively (on AMX: 3.2x per candidate, 2x per Adam step against fp32 in the default layout; README Performance), fp32 elsewhere (emulated bf16 is slower); true | false
grad_clip: 10.0
candidate_chunk: 256        # candidates per U-Net call
