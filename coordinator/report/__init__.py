"""Reports and summaries of a run, computed from its recording alone."""
