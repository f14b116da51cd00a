"""partminer.synth."""
