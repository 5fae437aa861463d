"""Real data: optical truth, BROAD datasets, model inputs from logs, validation, estimation."""
