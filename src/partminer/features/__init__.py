"""partminer.features."""
