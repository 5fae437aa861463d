"""Simulation: 6-DOF test bench, MARG sensor model, magnetic field, database generation."""
