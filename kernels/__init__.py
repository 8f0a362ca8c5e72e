"""Warp kernels, and nothing else: the host code that launches them lives in :mod:`morph`."""
