"""docker-compose files that run a scenario as containers."""
