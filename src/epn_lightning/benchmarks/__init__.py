"""Speed benchmarks of the data pipeline (figures printed and returned as dicts)."""
