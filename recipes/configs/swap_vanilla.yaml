# Vanilla diffusion on the swap demos: MIMIC-D's model, but each agent observes only itself.
dataset: datasets/swap_expert  # or official:swap (the official 100 demos)
policy:
  method: diffusion
  observation: {own_state: true, other_states: false}
train:
  steps: 50000
