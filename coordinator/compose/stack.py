"""The compose model as a Docker Swarm stack: `docker stack deploy -c docker-stack.yml gridswarm`.

`docker stack deploy` reads the compose file format 3 (the Docker CLI's own loader), not the Compose
Specification `docker compose` reads: it refuses services with profiles, ``depends_on`` with conditions and, on
Engine 20.10, a file without ``version``; it ignores ``build``. So the stack holds the services of the run itself
— router, coordinator, recorder, one per family, with the same images, commands and environment as the compose
file — and says what swarm needs instead of compose's start order:

- no order at all: every process keeps retrying the router until it is up, and replicas keep asking for an id
  until the coordinator answers (`gridswarm.claims`), so the services may start in any order;
- ``restart_policy: none``: a run is a job; a coordinator that ended would otherwise start the run again;
- the image's healthcheck only in the router: swarm kills a task that stays unhealthy, and the others probe the
  router, which may come up after them;
- ``endpoint_mode: dnsrr``: the service name resolves to the task itself, no virtual IP (swarm's virtual IPs
  need the kernel's IPVS, which not every host has; nothing here needs load balancing);
- the coordinator and the recorder share the ``runs`` volume, so both run on a manager node — the one where the
  stack is deployed from and the recording is collected.

The optional services (viewer, arduino, netem) stay compose's: run them with ``docker compose`` beside the stack
(the network is attachable).
"""

from __future__ import annotations

from typing import Any

VERSION = "3.8"  # the newest file format Engine 20.10's `docker stack deploy` reads
COMPOSE_ONLY = ("build", "pull_policy", "depends_on", "profiles")
SHARED_VOLUME = "runs"
ON_THE_MANAGER = {"constraints": ["node.role == manager"]}


def _deploy(service: dict[str, Any]) -> dict[str, Any]:
    deploy: dict[str, Any] = {**service.get("deploy", {}), "endpoint_mode": "dnsrr",
                              "restart_policy": {"condition": "none"}}
    if any(str(v).startswith(f"{SHARED_VOLUME}:") for v in service.get("volumes", [])):
        deploy["placement"] = ON_THE_MANAGER
    return deploy


def _service(service: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in service.items() if k not in COMPOSE_ONLY}
    return {**out, "healthcheck": out.get("healthcheck", {"disable": True}), "deploy": _deploy(service)}


def stack_dict(compose: dict[str, Any]) -> dict[str, Any]:
    """The stack file's model from the compose file's (`gridswarm.coordinator.compose.generate.compose_dict`)."""
    services = {name: _service(s) for name, s in compose["services"].items() if "profiles" not in s}
    return {"version": VERSION, "services": services, "networks": {"default": {"driver": "overlay",
                                                                                "attachable": True}},
            "volumes": compose["volumes"]}
