# MIMIC-D on the road demos: each agent's DiT sees its own and the other agents' current states.
# Paper settings (official schedule: 250 k steps: ~0.2 s per step, about 14 h, on a 2-core CPU).
dataset: datasets/road_expert  # or official:road (the official 400 demos)
policy:
  method: diffusion
  observation: {own_state: true, other_states: true}
train:
  steps: 250000
  batch_size: 32
  batching: independent  # each agent draws its own windows, as the official code
