# MLP behaviour cloning on the road demos: one deterministic MLP per agent (own + others' states),
# trained jointly, predicting the next waypoint.
dataset: datasets/road_expert  # or official:road (the official 400 demos)
policy:
  method: bc
  observation: {own_state: true, other_states: true}
  bc: {horizon: 1, n_action_steps: 1, hidden: [512, 512, 512]}
train:
  steps: 250000
  ema_decay: 0.0
