"""Learning core: scene encoder, velocity U-Net with variance head, the baselines' networks,
the trajectory spaces, losses, model and run configs."""
