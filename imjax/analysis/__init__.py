"""Scores, statistics and figures (README.md, "Layout")."""
