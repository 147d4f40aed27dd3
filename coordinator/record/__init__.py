"""Recording: the recorder process, the MCAP writer and reading recordings back."""
