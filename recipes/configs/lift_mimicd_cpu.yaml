# The CPU preset of recipes/reproduce.py on the lift: MIMIC-D with the paper's DiT at width 128
# (paper 256), 8,000 steps of batch 32 per agent, every policy step 5 frames, each arm observing
# the handles too, plans as offsets from the current state executed 10 steps a plan, no state
# noise (not tuned for the lift) and no condition dropout (the official settings: plan_frame
# absolute, condition_dropout 0.2). reproduce.py gives each method its own lines on top (--methods) and
# --overrides on top of those, for every method.
dataset: datasets/lift_expert
policy:
  method: diffusion
  frame_stride: 5  # a policy step is 5 frames (0.25 s)
  observation: {own_state: true, other_states: true, environment_state: true}
  diffusion:
    network: {width: 128, obs_token_width: 64}
    plan_frame: relative
    loss: {state_noise: 0.0, condition_dropout: 0.0}
    execution: {n_action_steps: 10}
train:
  steps: 8000
  batch_size: 32
  batching: independent
