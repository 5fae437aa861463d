"""Readers and writers: databases, datasets, BROAD, Betaflight blackbox, generic logs."""
