# MLP behaviour cloning on the swap demos: one deterministic MLP per agent (own + others' states),
# trained jointly, predicting the next waypoint.
dataset: datasets/swap_expert  # or official:swap (the official 100 demos)
policy:
  method: bc
  observation: {own_state: true, other_states: true}
  bc: {horizon: 1, n_action_steps: 1, hidden: [512, 512, 512]}
train:
  steps: 50000
  ema_decay: 0.0
