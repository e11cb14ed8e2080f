"""Reproducible speed and memory measurements of imitcli, reported as side-by-side ratios.

``python -m benchmarks.run [--quick]`` (``make bench``, ``imitcli bench``) runs them all; each module
also runs alone. The folder lives beside the package, not in it: it measures a source checkout.
"""
