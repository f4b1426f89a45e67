"""Image-based exploration (Ch. 3): horizons from floor segmentation, the frontier loop."""
