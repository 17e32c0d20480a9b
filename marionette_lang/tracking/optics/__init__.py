"""Optics: camera models, rig calibration, and triangulating LEDs from two or more cameras."""
