"""Warp kernels of warp-rsph, grouped by physics (installed as ``warp_rsph.kernels``).

Every kernel is built by a cached factory for one configuration (dimension, scalar type, and the
effects it contains), so a switched-off effect is absent from the compiled code.
"""
