"""The doctor's helpers: reading a run's records, the random policy's return, the rules and the report."""
