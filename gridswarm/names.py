"""The one place that owns names: Zenoh key expressions and Rerun entity paths.

Keys follow docs/architecture.md §2: ``gs/<run>/<family>/<id>/<channel>``; liveliness ``gs/<run>/alive/<family>/<id>``
(one token per process, named for its first agent: `gridswarm.participants`).
An agent id is ``<family>/<index>`` (``tcl/17``), so a key is ``gs/<run>/<agent id>/<channel>``.
"""

from __future__ import annotations

import re

ROOT = "gs"
VIEWER = "viewer"  # a read-only transport identity for observers (viewers, the launcher's own ear)
COORDINATOR = "coord/0"
RECORDER = "recorder/0"
_RUN = re.compile(r"^[A-Za-z0-9_\-]+$")


def check_run_id(run_id: str) -> str:
    if not _RUN.match(run_id):
        raise ValueError(f"run id {run_id!r} may hold only letters, digits, '_' and '-'")
    return run_id


def agent_id(family: str, index: int) -> str:
    return f"{family}/{index}"


def family_of(agent: str) -> str:
    return agent.split("/", 1)[0]


def key(run: str, agent: str, channel: str) -> str:
    """Key of one agent's channel: ``gs/<run>/<family>/<id>/<channel>``."""
    return f"{ROOT}/{run}/{agent}/{channel}"


def family_keys(run: str, family: str, channel: str) -> str:
    """Wildcard over every agent of one family on one channel."""
    return f"{ROOT}/{run}/{family}/*/{channel}"


def run_keys(run: str) -> str:
    return f"{ROOT}/{run}/**"


def coord_key(run: str, channel: str) -> str:
    """Coordinator channels: ``ref``, ``tick``, ``event``, ``status``."""
    return f"{ROOT}/{run}/coord/{channel}"


def history_key(run: str) -> str:
    """The recorder's queryable: everything it has written of the run so far (a late viewer's catch-up)."""
    return key(run, RECORDER, "history")


def alive_key(run: str, agent: str) -> str:
    return f"{ROOT}/{run}/alive/{agent}"


def ready_key(run: str, agent: str) -> str:
    """Declared once a participant knows every peer it must reach (see `gridswarm.runtime.agent`)."""
    return f"{ROOT}/{run}/ready/{agent}"


def alive_keys(run: str) -> str:
    return f"{ROOT}/{run}/alive/**"


def ready_keys(run: str) -> str:
    return f"{ROOT}/{run}/ready/**"


def split_key(key_expr: str) -> tuple[str, str, str] | None:
    """``gs/<run>/<family>/<id>/<channel>`` → (run, agent id, channel); None for any other shape."""
    parts = key_expr.split("/")
    if len(parts) != 5 or parts[0] != ROOT:
        return None
    return parts[1], f"{parts[2]}/{parts[3]}", parts[4]


def token_agent(key_expr: str) -> str:
    """The holder's id from a liveliness key ``gs/<run>/<alive|ready>/<family>/<id>`` (a process's first agent)."""
    parts = key_expr.split("/")
    return f"{parts[3]}/{parts[4]}"


def entity_path(agent: str, channel: str | None = None) -> str:
    """Rerun entity path of an agent (lowercase, slash-separated, grouped by family)."""
    return f"/{agent}" if channel is None else f"/{agent}/{channel}"
