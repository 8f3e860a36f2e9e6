# Vanilla diffusion on the road demos: MIMIC-D's model, but each agent observes only itself.
dataset: datasets/road_expert  # or official:road (the official 400 demos)
policy:
  method: diffusion
  observation: {own_state: true, other_states: false}
train:
  steps: 250000
