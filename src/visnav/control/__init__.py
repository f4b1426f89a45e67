"""Servo control laws: pure functions from a geometric estimate to a velocity screw."""
