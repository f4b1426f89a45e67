"""Pure functions on arrays: cameras, poses, (later) homographies.

This package imports nothing else from visnav except :mod:`visnav.errors`.
"""
