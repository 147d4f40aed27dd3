# Filled by the docker-compose issue; the launcher (`gridswarm run`) runs the same topology today.
services: {}
