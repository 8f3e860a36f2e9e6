# LatentToM-style ego and consensus latents on the swap demos (mimicd/baselines/latentom.py):
# each agent encodes its own observation (its own and the other agent's current state, as
# MIMIC-D's) into two latents, its DiT plans from them, and training keeps the agents'
# consensus latents consistent. No communication at execution (--policy.latentom.communicate
# true averages the consensus latents: a reference that needs it). MIMIC-D's budget otherwise.
dataset: datasets/swap_expert  # or official:swap (the official 100 demos)
policy:
  method: latentom
  observation: {own_state: true, other_states: true}
train:
  steps: 50000
  batching: paired  # the consistency term compares the agents' latents at the same moments
