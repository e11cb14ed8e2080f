"""Comparison reports across runs and the plots of one run."""
