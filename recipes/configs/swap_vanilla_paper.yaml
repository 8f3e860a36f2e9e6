# Vanilla diffusion at the settings of swap_mimicd_paper.yaml (benchmarks/results/swap.md):
# the paper size on the official demos; each agent observes only itself. The shipped
# models/swap_vanilla is this preset's 50,000 steps.
dataset: official:swap
policy:
  method: diffusion
  observation: {own_state: true, other_states: false}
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
