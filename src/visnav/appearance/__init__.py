"""Appearance of views: landmark patches and their kernel PCA features (Ch. 2, Sect. 4.2)."""
