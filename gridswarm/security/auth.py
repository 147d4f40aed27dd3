"""Message authentication: every message may carry an HMAC of its payload under its sender's key.

The MAC travels as the Zenoh attachment, so payloads (and recordings) are unchanged. Keys are generated per run
by the launcher into a credentials file (mode 0600): each participant's own key, and the keys of the
participants it must verify. A receiver rejects a message whose MAC is missing or wrong (``bad_mac``); replays
are caught by seq (duplicates, and anything older than the newest seq − `REPLAY_WINDOW`:
`gridswarm.security.seqwindow`).

What it does not do: a receiver holds its neighbours' keys, so it could forge their messages to others.
Transport authentication (Zenoh usrpwd / TLS) is the layer that keeps outsiders off the bus entirely:
``security.transport = "usrpwd"`` logs every session in to the run's router; ``"tls"`` does the same over mutual
TLS, each session presenting its own certificate of the run's CA (`gridswarm.security.tls`), and the router's access
control requires both the login and the certificate's common name of each participant.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from gridswarm.bus import Guard, Login
from gridswarm.errors import GridswarmError
from gridswarm.names import VIEWER
from gridswarm.plan import ProcessPlan
from gridswarm.security.tls import ROUTER, settings, tls_folder
from gridswarm.wire import MAX_PAYLOAD_BYTES, Drop, Envelope, Rejected, decode

if TYPE_CHECKING:
    import zenoh

    from gridswarm.config.scenario import Scenario

MAC_BYTES = 16


class CredentialsError(GridswarmError):
    pass


def sign(key: bytes, payload: bytes) -> bytes:
    return hmac.new(key, payload, hashlib.sha256).digest()[:MAC_BYTES]


def verify(key: bytes, payload: bytes, mac: bytes | None) -> bool:
    return mac is not None and hmac.compare_digest(sign(key, payload), mac)


class Credentials:
    """The keys one process holds: its own participants' (to sign) and everyone's it verifies."""

    def __init__(self, keys: dict[str, bytes], passwords: dict[str, str] | None = None) -> None:
        self.keys = keys
        self.passwords = passwords or {}  # Zenoh usrpwd, per participant (and an observer "viewer")

    @classmethod
    def generate(cls, participants: Iterable[str]) -> Credentials:
        names = list(participants)
        return cls({p: secrets.token_bytes(32) for p in names},
                   {p: secrets.token_urlsafe(18) for p in [*names, VIEWER]})

    @classmethod
    def load(cls, path: str | Path) -> Credentials:
        try:
            data = json.loads(Path(path).read_text())
            return cls({p: bytes.fromhex(k) for p, k in data["keys"].items()}, data.get("passwords", {}))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise CredentialsError(f"cannot read credentials {path}: {exc}") from None

    def save(self, path: str | Path) -> None:
        path = Path(path)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            json.dump({"keys": {p: k.hex() for p, k in self.keys.items()}, "passwords": self.passwords}, f)

    def key(self, participant: str) -> bytes | None:
        return self.keys.get(participant)

    def sign(self, participant: str, payload: bytes) -> bytes:
        key = self.keys.get(participant)
        if key is None:
            raise CredentialsError(f"no key for {participant} in these credentials")
        return sign(key, payload)

    def verify(self, participant: str, payload: bytes, mac: bytes | None) -> bool:
        key = self.keys.get(participant)
        return key is not None and verify(key, payload, mac)


def credentials_of(scenario: Scenario) -> Credentials | None:
    """The run's credentials when the scenario signs its messages."""
    sec = scenario.security
    if not sec.hmac:
        return None
    return _load(scenario)


def _load(scenario: Scenario) -> Credentials:
    sec = scenario.security
    if sec.credentials is None:
        raise CredentialsError("security.hmac is on but no security.credentials file is given")
    return Credentials.load(sec.credentials)


def mac_of(sample: zenoh.Sample) -> bytes | None:
    attachment = sample.attachment
    return attachment.to_bytes() if attachment is not None else None


def transport_login(scenario: Scenario, participant: str) -> Login | None:
    """(user, password[, TLS settings]) for a participant's Zenoh session when the run authenticates its
    transport."""
    if scenario.security.transport == "none":
        return None
    password = _load(scenario).passwords.get(participant)
    if password is None:
        raise CredentialsError(f"no transport password for {participant} in {scenario.security.credentials}")
    return Login(participant, password, _tls(scenario, participant))


def _tls(scenario: Scenario, identity: str) -> dict | None:
    if scenario.security.transport != "tls":
        return None
    return settings(tls_folder(str(scenario.security.credentials)), identity)


def access_control(scenario: Scenario, groups: dict[str, list[str]]) -> dict:
    """Zenoh ACL for the router: deny by default; everyone may subscribe under the run; each participant may put
    and hold liveliness tokens only on its own keys; the router delivers what it let in."""
    run = scenario.run.name
    everyone = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query"]
    rules = [
        {"id": "observe", "permission": "allow", "flows": ["ingress", "egress"], "messages": everyone,
         "key_exprs": [f"gs/{run}/**"]},
        {"id": "deliver", "permission": "allow", "flows": ["egress"],
         "messages": ["put", "liveliness_token", "reply", "declare_queryable"], "key_exprs": [f"gs/{run}/**"]},
    ]
    subjects = [{"id": "observer", "usernames": [VIEWER]} | _cert_names(scenario, VIEWER)]
    policies = [{"rules": ["observe", "deliver"], "subjects": ["observer"]}]
    for i, (user, speaks_for) in enumerate(groups.items()):
        own = [f"gs/{run}/coord/**" if who == "coord/0" else f"gs/{run}/{who}/**" for who in speaks_for]
        rules.append({"id": f"own-{i}", "permission": "allow", "flows": ["ingress"],
                      "messages": ["put", "delete", "declare_queryable", "reply"], "key_exprs": own})
        tokens = [f"gs/{run}/{kind}/{who}" for who in speaks_for for kind in ("alive", "ready")]
        rules.append({"id": f"token-{i}", "permission": "allow", "flows": ["ingress"], "messages": ["liveliness_token"],
                      "key_exprs": tokens})
        subjects.append({"id": f"p{i}", "usernames": [user]} | _cert_names(scenario, user))
        policies.append({"rules": ["observe", "deliver", f"own-{i}", f"token-{i}"], "subjects": [f"p{i}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def _cert_names(scenario: Scenario, user: str) -> dict[str, list[str]]:
    """Over TLS a subject must hold both the login and the certificate of its identity."""
    return {"cert_common_names": [user]} if scenario.security.transport == "tls" else {}


def router_auth(scenario: Scenario) -> Guard:
    """(usrpwd, access_control, TLS listener) settings of the run's router; writes the password dictionary (mode
    0600) beside the credentials file."""
    creds = _load(scenario)
    groups = ProcessPlan.of(scenario).login_groups()
    names = list(groups)
    users = Path(str(scenario.security.credentials)).parent / "zenoh-users.txt"
    fd = os.open(users, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.writelines(f"{p}:{creds.passwords[p]}\n" for p in [*names, VIEWER])
    router_password = secrets.token_urlsafe(18)
    usrpwd = {"user": "router", "password": router_password, "dictionary_file": str(users)}
    return Guard(usrpwd, access_control(scenario, groups), _tls(scenario, ROUTER))


def authentic(
    payload: bytes, mac: bytes | None, sender: str, credentials: Credentials | None, max_bytes: int = MAX_PAYLOAD_BYTES
) -> Envelope:
    """Every receiver's first step: the MAC (when the run signs), then `decode`, then that the envelope speaks for
    the key it came on. Raises `Rejected` with the reason."""
    if credentials is not None and not credentials.verify(sender, payload, mac):
        raise Rejected(Drop.BAD_MAC, "missing or wrong MAC")
    env = decode(payload, max_bytes)
    if env.src != sender:
        raise Rejected(Drop.SRC_MISMATCH, f"src {env.src!r} on {sender}'s key")
    return env
