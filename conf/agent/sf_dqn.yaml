# Successor-feature DQN (Algorithm 1). Paper values: episodes (M) 50, gamma 0.9, lr 5e-4.
widths: [16, 32, 64]        # U-Net encoder widths (3 levels)
gamma: 0.9
lr: 5.0e-4
batch_size: 32              # B
episodes: 50                # M
n_policy_iter: 2            # target-network updates per episode
n_optim_iter: 10            # Adam steps per policy iteration
target_eval: online         # Psi(S', A') by the online network (Algorithm 1) or "target" (DQN)
epsilon_start: 0.0          # greedy rollouts, as Algorithm 1; > 0 for epsilon-greedy ablations
epsilon_end: 0.0
epsilon_decay_episodes: 25
bf16: true                  # bf16 autocast + channels-last on CPU (about 4x faster on AMX/AVX512-bf16 cores)
grad_clip: 10.0
candidate_chunk: 256        # candidates per U-Net call
