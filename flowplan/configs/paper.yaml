# The paper's sizes: U-Net base 128, multipliers (1, 2, 4); variance head 4 x 512, SiLU.
preset: paper
model:
  loss:
    variance_coupling: coupled
train:
  batch_size: 64
  lr: 0.0003
  warmup_steps: 1000
  max_steps: 200000
  val_every: 2000
  checkpoint_every: 2000
