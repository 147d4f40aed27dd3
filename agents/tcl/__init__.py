"""Thermostatically controlled loads (thesis ch. 3): hybrid and phase models, DelayC, the utility's load following."""
