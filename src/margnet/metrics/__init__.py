"""Metrics: Pearson r, double integration over windows, trajectory errors (ATE / RTE)."""
