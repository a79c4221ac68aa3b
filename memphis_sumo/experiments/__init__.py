"""Experiment drivers: each runs one experiment (demo, compare, traffic runs) from the layers below and hands its results to report/ for formatting."""
