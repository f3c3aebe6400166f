# ablation of cpu-small-route: goal jitter (half the samples: the goal moved along its heading by up to 25 % of its distance, its speed scaled alike)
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
  augment: {perturb: 0.5, goal_jitter: 0.5}
