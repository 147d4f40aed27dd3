"""The utility coordinator: announces the run, drives its steps, ends it and writes the summary."""
