# MADiff-style teammate modelling on the swap demos (mimicd/baselines/madiff.py): each agent's
# DiT plans both agents' futures from its own observation (its own and the other agent's current
# state, as MIMIC-D's) and executes its own part. MIMIC-D's settings and budget otherwise.
dataset: datasets/swap_expert  # or official:swap (the official 100 demos)
policy:
  method: madiff
  observation: {own_state: true, other_states: true}
train:
  steps: 50000
