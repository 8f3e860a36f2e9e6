# MADiff-style teammate modelling (mimicd/baselines/madiff.py): each agent's DiT plans the whole
# team's action chunk from its own observation (its own and the others' current states, as
# MIMIC-D's) and executes its own part.
# On the swap: MIMIC-D's shipped recipe (swap_mimicd_paper.yaml: the paper size, the official
# demos and schedule, condition dropout off), the method changed alone.
dataset: official:swap
policy:
  method: madiff
  observation: {own_state: true, other_states: true}
  diffusion:
    loss: {condition_dropout: 0.0}
train:
  steps: 50000
  ema_warmup: true
  amp: auto  # bf16 where the hardware multiplies it natively, else fp32
  compile: auto  # compiled on CPUs with native bf16 (runs of 10,000 steps or more)
  threads: 2
  checkpoint_every: 2500
  keep_last: 20
