"""Hard cases, the blow-up guard, input validation and determinism (issue 7). Small CPU versions; the full
versions are benchmarks/stability_gpu.py and benchmarks/determinism_gpu.py."""
