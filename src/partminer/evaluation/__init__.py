"""partminer.evaluation."""
