# Trains usefully on 2 CPU cores in minutes. Keys override the preset; unknown keys are an error.
preset: cpu-small
# The preset: per-slot context, the residual B-spline space, U-Net base 64, sigma on the ego's error.
model: {}
train:
  batch_size: 32
  lr: 0.001
  warmup_steps: 100
  max_steps: 3000
  val_every: 200
  checkpoint_every: 200
