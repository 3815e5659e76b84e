"""Architectures composing core components into agents (README.md, "Layout")."""
