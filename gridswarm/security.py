"""Message authentication: every message may carry an HMAC of its payload under its sender's key.

The MAC travels as the Zenoh attachment, so payloads (and recordings) are unchanged. Keys are generated per run
by the launcher into a credentials file (mode 0600): each participant's own key, and the keys of the
participants it must verify. A receiver rejects a message whose MAC is missing or wrong (``bad_mac``); replays
are caught by seq (duplicates, and anything older than the newest seq − `REPLAY_WINDOW`).

What it does not do: a receiver holds its neighbours' keys, so it could forge their messages to others.
Transport authentication (Zenoh usrpwd / TLS) is the layer that keeps outsiders off the bus entirely.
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

from gridswarm.errors import GridswarmError

if TYPE_CHECKING:
    import zenoh

    from gridswarm.config import Scenario

MAC_BYTES = 16
REPLAY_WINDOW = 64  # seqs older than the newest seen minus this are rejected as replays


class CredentialsError(GridswarmError):
    pass


def sign(key: bytes, payload: bytes) -> bytes:
    return hmac.new(key, payload, hashlib.sha256).digest()[:MAC_BYTES]


def verify(key: bytes, payload: bytes, mac: bytes | None) -> bool:
    return mac is not None and hmac.compare_digest(sign(key, payload), mac)


class Credentials:
    """The keys one process holds: its own participants' (to sign) and everyone's it verifies."""

    def __init__(self, keys: dict[str, bytes]) -> None:
        self.keys = keys

    @classmethod
    def generate(cls, participants: Iterable[str]) -> Credentials:
        return cls({p: secrets.token_bytes(32) for p in participants})

    @classmethod
    def load(cls, path: str | Path) -> Credentials:
        try:
            data = json.loads(Path(path).read_text())
            return cls({p: bytes.fromhex(k) for p, k in data["keys"].items()})
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise CredentialsError(f"cannot read credentials {path}: {exc}") from None

    def save(self, path: str | Path) -> None:
        path = Path(path)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            json.dump({"keys": {p: k.hex() for p, k in self.keys.items()}}, f)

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
    if sec.credentials is None:
        raise CredentialsError("security.hmac is on but no security.credentials file is given")
    return Credentials.load(sec.credentials)


def mac_of(sample: zenoh.Sample) -> bytes | None:
    attachment = sample.attachment
    return attachment.to_bytes() if attachment is not None else None
