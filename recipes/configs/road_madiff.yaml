# MADiff-style teammate modelling on the road demos (mimicd/baselines/madiff.py): each agent's
# DiT plans all three agents' futures from its own observation (its own and the others' current
# states, as MIMIC-D's) and executes its own part. MIMIC-D's settings and budget otherwise.
dataset: datasets/road_expert  # or official:road (the official 400 demos)
policy:
  method: madiff
  observation: {own_state: true, other_states: true}
train:
  steps: 250000
