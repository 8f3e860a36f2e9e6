# Two-arm lift MA-GAIL as the paper trains it: per-arm generators and one shared discriminator
# on expert (observation, next action) pairs, no environment rollouts. The arm observes what
# lift_mimicd.yaml's does; time is subsampled 5x; it replans every policy step (0.25 s).
# The shipped models/lift_magail is this preset with --dataset datasets/lift_wide.
dataset: datasets/lift_expert
policy:
  method: magail
  frame_stride: 5
  observation: {own_state: true, other_states: true, environment_state: true, environment_start: true}
  magail: {horizon: 1, n_action_steps: 1, noise_dim: 0}
train:
  steps: 50000
  ema_decay: 0.0
  threads: 2
