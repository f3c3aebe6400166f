"""What every layer may import: errors, named constants, atomic file writes,
plane geometry and progress reporting. Nothing here imports torch or another
flowplan package."""
