"""Features: IMUf signal features, the channel grammar, the online channel computation."""
