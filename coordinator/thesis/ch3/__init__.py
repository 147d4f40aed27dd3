"""Thesis ch. 3: de-synchronization of TCLs, distributed averaging and load following."""
