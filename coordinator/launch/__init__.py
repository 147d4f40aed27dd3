"""Launching runs: the swarm of processes, the in-process engine, and the faults the launcher injects."""
