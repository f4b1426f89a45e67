"""Experiments: each is a function from a config to an output folder holding
``result.json`` (or ``summary.json``) and PNG figures. Only this layer (and the
tests) puts a simulator and a mission together and reads the ground truth."""
