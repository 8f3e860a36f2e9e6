# LatentToM-style ego and consensus latents (mimicd/baselines/latentom.py): each agent encodes
# its own observation (its own and the others' current states, as MIMIC-D's) into two latents,
# its DiT plans from them, and training keeps the agents' consensus latents consistent. No
# communication at execution (--policy.latentom.communicate true averages the consensus latents:
# a reference that needs it).
# On the road: MIMIC-D's shipped recipe (road_mimicd_w128.yaml: width 128, the official 400
# demos, condition dropout off, continued run by run from its folder: 210,036 steps in all for
# models/road_mimicd, the last 24,000 cosine-decayed from 1e-4; planned with plan_bound 0.1),
# the method changed alone.
dataset: official:road
policy:
  method: latentom
  observation: {own_state: true, other_states: true}
  diffusion:
    network: {width: 128}
    loss: {condition_dropout: 0.0}
    execution: {plan_bound: 0.1}  # as road_mimicd plans: no run-away plan steps
train:
  steps: 50000
  batching: paired  # the consistency term compares the agents' latents at the same moments
  amp: auto  # bf16 where the hardware multiplies it natively, else fp32
  compile: auto  # compiled on CPUs with native bf16 (runs of 10,000 steps or more)
  threads: 2
  checkpoint_every: 2500
  keep_last: 30
