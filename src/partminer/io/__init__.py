"""partminer.io."""
