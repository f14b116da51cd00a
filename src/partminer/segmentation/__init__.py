"""partminer.segmentation."""
