"""Hard cases, the blow-up guard, input validation and determinism. Small CPU versions; the full
versions are benchmarks/stability_gpu.py and benchmarks/determinism_gpu.py."""
