# MIMIC-D on the swap demos: each agent's DiT sees its own and the other agents' current states.
# Paper settings (official schedule: 50 k steps: ~0.2 s per step, about 3 h, on a 2-core CPU).
dataset: datasets/swap_expert  # or official:swap (the official 100 demos)
policy:
  method: diffusion
  observation: {own_state: true, other_states: true}
train:
  steps: 50000
  batch_size: 32
  batching: independent  # each agent draws its own windows, as the official code
