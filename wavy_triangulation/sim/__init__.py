"""Simulation of the wavy water-air interface (numpy only)."""
