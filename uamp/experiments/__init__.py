"""Running methods on scenarios: evaluation, benchmarks (and later training grids)."""
