"""Generators (thesis ch. 4): second-order conformist–contrarian Kuramoto machines, their systems and stability."""
