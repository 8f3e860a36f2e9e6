# Centralized diffusion on the swap demos: one DiT over all agents' plans, conditioned on the
# joint state. Needs communication at execution: an upper-bound reference, not decentralized.
dataset: datasets/swap_expert  # or official:swap (the official 100 demos)
policy:
  method: centralized
train:
  steps: 50000
  batching: paired  # one joint plan: time-aligned windows of all agents
