"""Thesis ch. 2: DAPI and RADAPI secondary frequency control of a microgrid (Tables 2.1–2.4)."""
