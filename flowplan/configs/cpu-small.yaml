# Trains usefully on 2 CPU cores in minutes. Keys override the preset; unknown keys are an error.
preset: cpu-small
model:
  loss:
    variance_coupling: coupled
train:
  batch_size: 32
  lr: 0.001
  warmup_steps: 100
  max_steps: 5000
  val_every: 200
  checkpoint_every: 200
