"""Speed benchmarks: run each as ``uv run python -m benchmarks.<name>`` (see README.md)."""
