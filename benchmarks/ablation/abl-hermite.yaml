# ablation of cpu-small-route: the Hermite reference (route tokens kept)
preset: cpu-small
model:
  encoder: {route: true, ego_history: current}
  space: {reference: hermite}
train:
  batch_size: 32
  lr: 0.001
  warmup_steps: 100
  max_steps: 4000
  val_every: 250
  checkpoint_every: 250
  augment: {perturb: 0.5}
