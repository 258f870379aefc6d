"""Data: loaders for every source format, the synthetic default set, windows and statistics."""
