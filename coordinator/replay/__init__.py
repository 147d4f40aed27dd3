"""Replaying recordings into Rerun or back onto Zenoh."""
