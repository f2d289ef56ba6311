"""Scenario files (TOML) and their validation; the built-in scenarios live in ``data/``."""
