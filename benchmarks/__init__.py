"""wrenchtab benchmark suite: ``python -m benchmarks [--quick] [SECTION ...]``."""
