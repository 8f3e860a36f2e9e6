# Two-arm lift Vanilla diffusion: lift_mimicd.yaml with each arm observing only its own pose,
# its gripper and the handles, never the other arm (benchmarks/results/lift.md).
dataset: datasets/lift_expert
policy:
  method: diffusion
  frame_stride: 5
  observation: {own_state: true, other_states: false, environment_state: true, environment_start: true}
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
