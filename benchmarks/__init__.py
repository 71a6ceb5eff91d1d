"""Speed and memory figures (`make bench`): each bench_*.py measures against a reference in the same run."""
