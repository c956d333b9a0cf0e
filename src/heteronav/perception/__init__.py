"""Perception: stereo, calibration, structure from motion, markers."""
