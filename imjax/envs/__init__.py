"""Worlds as pure functions (DESIGN.md layer 2)."""
