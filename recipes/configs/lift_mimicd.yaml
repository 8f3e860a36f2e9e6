# Two-arm lift MIMIC-D on the shipped 100 scripted demos (datasets/lift_expert), sized for a
# 2-core CPU (benchmarks/results/lift.md). Time is subsampled 5x: a policy step is 5 frames
# (0.25 s), so a plan of H = 25 covers 6.25 s of the 35 s episode and the arms replan every
# h = 10 steps (2.5 s), 14 times an episode. Each arm observes its own pose and gripper, the
# other arm's, and both handle positions. The shipped models are this preset with start
# windows drawn 20x as often (--train.start_frames 20 --train.start_weight 20):
# models/lift_mimicd_hold with --dataset datasets/lift_hold (20,312 steps, then 40,000 more
# from the folder: --init_from models/lift_mimicd_hold --train.steps 40000
# --train.ema_warmup false), and models/lift_mimicd continued 40,000 steps from it the same way
# with --dataset datasets/lift_wide (models/lift_mimicd/config.json holds the last run's).
dataset: datasets/lift_expert
policy:
  method: diffusion
  frame_stride: 5
  observation: {own_state: true, other_states: true, environment_state: true, environment_start: true}
  diffusion:
    horizon: 25
    plan_frame: relative
    network: {width: 128}
    loss: {condition_dropout: 0.0}
    execution: {n_action_steps: 10, num_inference_steps: 10}
train:
  steps: 500000
  amp: auto  # bf16 where the hardware multiplies it natively, else fp32
  compile: auto
  threads: 2
  checkpoint_every: 2500
  keep_last: 40
