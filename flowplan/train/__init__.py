"""Training: configs, the training loop, checkpoints."""
