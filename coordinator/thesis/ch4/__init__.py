"""Thesis ch. 4: inter-area oscillations of the Kundur two-area system as a CC-Kuramoto network."""
