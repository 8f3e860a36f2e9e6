# MA-GAIL on the swap demos as the paper trains it: per-agent generators and one shared
# discriminator on expert (observation, next waypoint) pairs, no environment rollouts.
dataset: datasets/swap_expert  # or official:swap (the official 100 demos)
policy:
  method: magail
  observation: {own_state: true, other_states: true}
  magail: {horizon: 1, n_action_steps: 1, noise_dim: 0}
train:
  steps: 50000
  ema_decay: 0.0
