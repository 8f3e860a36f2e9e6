# Centralized diffusion on the road demos: one DiT over all agents' plans, conditioned on the
# joint state. Needs communication at execution: an upper-bound reference, not decentralized.
dataset: datasets/road_expert  # or official:road (the official 400 demos)
policy:
  method: centralized
train:
  steps: 250000
  batching: paired  # one joint plan: time-aligned windows of all agents
