# Two-arm lift MLP behaviour cloning on the shipped demos: one deterministic MLP per arm,
# trained jointly, predicting the next policy step's action from what lift_mimicd.yaml's arm
# observes (its own pose and gripper, the other arm's, the handles now and at the start). Time
# is subsampled 5x as for MIMIC-D; BC replans every policy step (0.25 s).
# The shipped models/lift_bc is this preset with --dataset datasets/lift_grasp_cue.
dataset: datasets/lift_expert
policy:
  method: bc
  frame_stride: 5
  observation: {own_state: true, other_states: true, environment_state: true, environment_start: true}
  bc: {horizon: 1, n_action_steps: 1, hidden: [512, 512, 512]}
train:
  steps: 50000
  ema_decay: 0.0
  threads: 2
