# A tiny run that checks an installation in seconds (any dataset: --dataset=DIR).
dataset: datasets/swap_expert
policy:
  method: diffusion
  diffusion:
    horizon: 8
    network: {width: 32, depth: 1, heads: 2, obs_token_width: 16}
train:
  steps: 20
  batch_size: 8
  log_every: 5
  checkpoint_every: 10
  keep_last: 2
  device: cpu
