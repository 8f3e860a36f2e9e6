# Centralized diffusion on the road demos: one DiT over all agents' plans, conditioned on the
# joint state. Needs communication at execution: an upper-bound reference, not decentralized.
dataset: official:road
policy:
  method: centralized
train:
  steps: 250000
  batch_size: 32
