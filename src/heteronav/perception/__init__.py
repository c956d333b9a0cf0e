"""Perception: stereo depth, learned matching, calibration, structure from motion, markers."""
