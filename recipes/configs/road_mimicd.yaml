# MIMIC-D on the road demos: each agent's DiT sees its own and the other agents' current states.
# The paper's settings throughout (every field not named here is at its paper default).
dataset: datasets/road_expert  # or official:road (the official 400 demos)
policy:
  method: diffusion
  observation: {own_state: true, other_states: true}
train:
  steps: 250000
