# Vanilla diffusion at the settings of road_mimicd_w128.yaml (benchmarks/results/road.md):
# width 128 on the official 400 demos, condition dropout off; each agent observes only itself.
# Trained a working day at a time toward the official 250,000 steps (SIGINT stops a run
# cleanly; the next day continues from its shipped folder with --init_from models/road_vanilla).
dataset: official:road
policy:
  method: diffusion
  observation: {own_state: true, other_states: false}
  diffusion:
    network: {width: 128}
    loss: {condition_dropout: 0.0}
train:
  steps: 250000
  amp: auto  # bf16 where the hardware multiplies it natively, else fp32
  compile: auto  # compiled on CPUs with native bf16 (runs of 10,000 steps or more)
  threads: 2
  checkpoint_every: 2500
  keep_last: 30
