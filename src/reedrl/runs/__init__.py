"""A run: its config and presets, run directory and file names, logging, reward reuse, and
building and training it (:mod:`reedrl.runs.train`)."""
