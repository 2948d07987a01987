"""Reports: text summaries and (matplotlib) figures of runs; never computes metrics."""
