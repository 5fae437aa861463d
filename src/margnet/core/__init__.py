"""Core: records, frames, configs, errors, provenance (every other stage builds on these)."""
