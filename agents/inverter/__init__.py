"""Microgrid inverters (thesis ch. 2): droop control with DAPI, RADAPI or CAPI secondary control."""
