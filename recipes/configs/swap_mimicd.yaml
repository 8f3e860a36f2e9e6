# MIMIC-D on the swap demos: each agent's DiT sees its own and the other agents' current states.
# The paper's settings throughout (every field not named here is at its paper default).
dataset: datasets/swap_expert  # or official:swap (the official 100 demos)
policy:
  method: diffusion
  observation: {own_state: true, other_states: true}
train:
  steps: 50000
