# The CPU preset of recipes/reproduce.py on the road: MIMIC-D with the paper's DiT at width 128
# (paper 256), 8,000 steps of batch 32 per agent, plans as offsets from the current state,
# state noise 0.007 in training (about a fifth of the mean demonstrated step, 0.034) and no
# condition dropout (the official settings: plan_frame absolute, state_noise 0,
# condition_dropout 0.2). reproduce.py gives each method its own lines on top (--methods) and
# --overrides on top of those, for every method.
dataset: official:road
policy:
  method: diffusion
  observation: {own_state: true, other_states: true}
  diffusion:
    network: {width: 128, obs_token_width: 64}
    plan_frame: relative
    loss: {state_noise: 0.007, condition_dropout: 0.0}
    execution: {n_action_steps: 1}
train:
  steps: 8000
  batch_size: 32
  batching: independent
