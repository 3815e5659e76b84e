"""Worlds as pure functions (README.md, "Layout")."""
