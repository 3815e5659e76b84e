"""Scores, statistics and figures (DESIGN.md layer 6)."""
