"""``tsmc bench``: benchmarks, each printed beside a ceiling measured in the same run."""
