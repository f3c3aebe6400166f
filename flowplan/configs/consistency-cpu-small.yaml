# The consistency baseline's tuning run: cpu-small, started from the diffusion baseline
# (flowplan train --config configs/consistency-cpu-small.yaml --init-from DIFFUSION.pt --init-scope all ...).
# Half the from-scratch learning rate: the run refines a trained model. The pair schedule
# (model.consistency.halve_every etc.) is ConsistencyConfig's default.
preset: cpu-small
method: consistency
model:
  loss:
    variance_coupling: coupled
train:
  batch_size: 32
  lr: 0.0005
  warmup_steps: 100
  max_steps: 1500
  val_every: 200
  checkpoint_every: 200
