"""partminer.analysis."""
