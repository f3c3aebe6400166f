"""Learning core: scene encoder, velocity U-Net with variance head, losses."""
