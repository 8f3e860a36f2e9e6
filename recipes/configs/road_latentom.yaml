# LatentToM-style ego and consensus latents on the road demos (mimicd/baselines/latentom.py):
# each agent encodes its own observation (its own and the others' current states, as MIMIC-D's)
# into two latents, its DiT plans from them, and training keeps the agents' consensus latents
# consistent. No communication at execution. MIMIC-D's budget otherwise.
dataset: datasets/road_expert  # or official:road (the official 400 demos)
policy:
  method: latentom
  observation: {own_state: true, other_states: true}
train:
  steps: 250000
  batching: paired  # the consistency term compares the agents' latents at the same moments
