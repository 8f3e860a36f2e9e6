# MIMIC-D on the swap demos, for a 30-minute CPU budget (benchmarks/time_to_quality.py): the
# paper's network and data, a 5x peak learning rate with warm-up and cosine decay to 0 over
# the steps a 2-core CPU runs in 30 minutes, and condition dropout off (the evaluation samples
# without guidance). A candidate, short of its target so far, and the baseline the levers of
# benchmarks/results/time_to_quality.md are measured against (their commands build on it). The
# best measured so far adds --policy.diffusion.plan_frame relative
# --policy.diffusion.network.width 128 --train.steps 9000: 92.0 total collisions after 12
# minutes, against <= 18.0 after 30.
dataset: datasets/swap_expert
policy:
  method: diffusion
  observation: {own_state: true, other_states: true}
  diffusion:
    loss: {condition_dropout: 0.0}
train:
  steps: 9000
  lr: 1.0e-3
  lr_schedule: cosine
  warmup_steps: 500
  ema_warmup: true
  checkpoint_every: 1000
