# ablation of cpu-small-route: twice the data (runs/train-data/cache-2x: the shipped 20,000 samples (generate --seed 7) and 20,000 more (--seed 8), 40,000)
preset: cpu-small
model:
  encoder: {route: true, ego_history: current}
  space: {reference: route}
train:
  batch_size: 32
  lr: 0.001
  warmup_steps: 100
  max_steps: 4000
  val_every: 250
  checkpoint_every: 250
  augment: {perturb: 0.5}
