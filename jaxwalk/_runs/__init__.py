"""Runs: result folders with checkpoints and resume, runs over several processes."""
