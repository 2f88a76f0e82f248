"""Neural networks: actors, critics (and later the intent predictor)."""
