"""Visualisation outputs for external viewers: Rerun recordings (the ``viz`` extra)."""
