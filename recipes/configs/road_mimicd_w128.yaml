# The best road run so far (benchmarks/results/road.md): MIMIC-D at width 128 on the official
# 400 demos, condition dropout off; the recorded run stopped at 40,000 of these 50,000 steps
# (the official schedule is 250,000). About 2 h per 40,000 steps on a 2-core CPU.
dataset: official:road
policy:
  method: diffusion
  observation: {own_state: true, other_states: true}
  diffusion:
    network: {width: 128}
    loss: {condition_dropout: 0.0}
train:
  steps: 50000
  amp: auto  # bf16 where the hardware multiplies it natively, else fp32
  compile: auto  # compiled on CPUs with native bf16 (runs of 10,000 steps or more)
  threads: 2
  checkpoint_every: 2500
  keep_last: 30
