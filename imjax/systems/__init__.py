"""Architectures composing core components into agents (DESIGN.md layer 3)."""
