"""File input and output: atomic writes, images, telemetry CSV, JSON."""
