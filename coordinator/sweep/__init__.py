"""Parameter sweeps: one run per grid point, a table and a heat map."""
