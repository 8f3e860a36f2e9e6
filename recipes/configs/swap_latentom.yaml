# LatentToM-style ego and consensus latents (mimicd/baselines/latentom.py): each agent encodes
# its own observation (its own and the others' current states, as MIMIC-D's) into two latents,
# its DiT plans from them, and training keeps the agents' consensus latents consistent. No
# communication at execution (--policy.latentom.communicate true averages the consensus latents:
# a reference that needs it).
# On the swap: MIMIC-D's shipped recipe (swap_mimicd_paper.yaml: the paper size, the official
# demos and schedule, condition dropout off), the method changed alone.
dataset: official:swap
policy:
  method: latentom
  observation: {own_state: true, other_states: true}
  diffusion:
    loss: {condition_dropout: 0.0}
train:
  steps: 50000
  batching: paired  # the consistency term compares the agents' latents at the same moments
  ema_warmup: true
  amp: auto  # bf16 where the hardware multiplies it natively, else fp32
  compile: auto  # compiled on CPUs with native bf16 (runs of 10,000 steps or more)
  threads: 2
  checkpoint_every: 2500
  keep_last: 20
