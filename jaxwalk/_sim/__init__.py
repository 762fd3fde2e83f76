"""Simulation: energy accounting, solvers, event strategies, rollouts and batches."""
