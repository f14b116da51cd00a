"""partminer.viz."""
