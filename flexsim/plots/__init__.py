"""Figures: the standard layouts of runs, and the figures of comparison and diagnosis reports."""
