"""Image processing: features and matching (later: floor segmentation, horizons)."""
