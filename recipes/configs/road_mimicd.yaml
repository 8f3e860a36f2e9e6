# MIMIC-D on the road demos: each agent's DiT sees its own and the other agents' current states.
# Paper settings (official schedule: 250 k steps; about 0.1 s per step on a 2-core CPU with bf16).
dataset: official:road
policy:
  method: diffusion
  observation: {own_state: true, other_states: true}
train:
  steps: 250000
  batch_size: 32
  batching: independent  # each agent draws its own windows, as the official code
