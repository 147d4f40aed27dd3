"""Scenario configuration: the TOML models, where each field sits in its file, and environment variables."""
