# The swap run that met the paper's collision number (benchmarks/results/swap.md): MIMIC-D at
# the paper size on the official demos, the official schedule, condition dropout off (the
# official code trains with 0.2 but samples without guidance). About 2.6 h on a 2-core CPU.
dataset: official:swap
policy:
  method: diffusion
  observation: {own_state: true, other_states: true}
  diffusion:
    loss: {condition_dropout: 0.0}
train:
  steps: 50000
  ema_warmup: true  # the run used the warm-up (beyond ~9,000 steps it is the plain 0.999)
  amp: auto  # bf16 where the hardware multiplies it natively, else fp32
  compile: auto  # compiled on CPUs with native bf16 (runs of 10,000 steps or more)
  threads: 2
  checkpoint_every: 2500
  keep_last: 20
