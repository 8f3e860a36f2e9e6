# MA-GAIL on the road demos as the paper trains it: per-agent generators and one shared
# discriminator on expert (observation, next waypoint) pairs, no environment rollouts.
dataset: datasets/road_expert  # or official:road (the official 400 demos)
policy:
  method: magail
  observation: {own_state: true, other_states: true}
  magail: {horizon: 1, n_action_steps: 1, noise_dim: 0}
train:
  steps: 250000
  ema_decay: 0.0
