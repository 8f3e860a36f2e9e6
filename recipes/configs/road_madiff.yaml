# MADiff-style teammate modelling (mimicd/baselines/madiff.py): each agent's DiT plans the whole
# team's action chunk from its own observation (its own and the others' current states, as
# MIMIC-D's) and executes its own part.
# On the road: MIMIC-D's shipped recipe (road_mimicd_w128.yaml: width 128, the official 400
# demos, condition dropout off, continued run by run from its folder: 210,036 steps in all for
# models/road_mimicd, the last 24,000 cosine-decayed from 1e-4; planned with plan_bound 0.1),
# the method changed alone.
dataset: official:road
policy:
  method: madiff
  observation: {own_state: true, other_states: true}
  diffusion:
    network: {width: 128}
    loss: {condition_dropout: 0.0}
    execution: {plan_bound: 0.1}  # as road_mimicd plans: no run-away plan steps
train:
  steps: 50000
  amp: auto  # bf16 where the hardware multiplies it natively, else fp32
  compile: auto  # compiled on CPUs with native bf16 (runs of 10,000 steps or more)
  threads: 2
  checkpoint_every: 2500
  keep_last: 30
