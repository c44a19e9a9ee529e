"""Sessions of the LoRa command link: the key schedule of the handshake and the per-session state.

Replay protection must not depend on either side's disk (a robot or a host that restarts has
forgotten its counters). So, as in LoRaWAN 1.1's join procedure, the two ends open a *session*
first (the whole exchange is described in ``docs/command-link-session.md``):

1. host -> robot :class:`~dynslam.devices.radio.frames.JoinRequest` (the host's fresh 16-byte nonce);
2. robot -> host :class:`~dynslam.devices.radio.frames.JoinAccept` (that nonce echoed, the robot's
   fresh 16-byte nonce); both tagged with the long-term key;
3. both derive the session key :func:`session_key` (HKDF-SHA256 of the long-term key, salted
   with both nonces) and count their frames from 0 again;
4. the host's first frame under the session key (a status request) confirms the key to the
   robot, the robot's status reply confirms it to the host.

A frame of another session (recorded before a restart) fails its tag; an old handshake replayed
cannot re-open an old session, because the robot answers every new host nonce with a new nonce
of its own.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass, field

from dynslam.devices.radio.frames import NONCE_BYTES, Counter, ReplayGuard

__all__ = ["SESSION_ID_BYTES", "SESSION_KEY_BYTES", "Session", "hkdf_sha256", "new_nonce",
           "session_id", "session_key"]

#: Length of a derived session key (one SHA-256 block).
SESSION_KEY_BYTES = 32
#: Length of :func:`session_id`.
SESSION_ID_BYTES = 8
_KEY_INFO = b"dynslam-lora/1 session key"
_ID_INFO = b"dynslam-lora/1 session id"


def new_nonce() -> bytes:
    """A fresh nonce from the operating system's CSPRNG (:func:`secrets.token_bytes`)."""
    return secrets.token_bytes(NONCE_BYTES)


def hkdf_sha256(ikm: bytes, salt: bytes, info: bytes, length: int = SESSION_KEY_BYTES) -> bytes:
    """HKDF with HMAC-SHA256 (RFC 5869): extract with ``salt``, expand to ``length`` bytes."""
    if not 0 < length <= 255 * hashlib.sha256().digest_size:
        raise ValueError(f"HKDF-SHA256 gives 1..8160 bytes, not {length}")
    prk = hmac.new(salt or bytes(hashlib.sha256().digest_size), ikm, hashlib.sha256).digest()
    out = b""
    block = b""
    i = 1
    while len(out) < length:
        block = hmac.new(prk, block + info + bytes([i]), hashlib.sha256).digest()
        out += block
        i += 1
    return out[:length]


def session_key(key: bytes, host_nonce: bytes, robot_nonce: bytes) -> bytes:
    """The session key: HKDF-SHA256(IKM = long-term key, salt = host_nonce || robot_nonce,
    info = b"dynslam-lora/1 session key"), 32 bytes."""
    if len(host_nonce) != NONCE_BYTES or len(robot_nonce) != NONCE_BYTES:
        raise ValueError(f"nonces have {NONCE_BYTES} bytes")
    return hkdf_sha256(key, host_nonce + robot_nonce, _KEY_INFO)


def session_id(key: bytes) -> bytes:
    """A public name for the session of session key ``key`` (8 bytes of an HMAC under it):
    equal on both ends exactly when they hold the same key; reveals nothing of it."""
    return hmac.new(key, _ID_INFO, hashlib.sha256).digest()[:SESSION_ID_BYTES]


@dataclass
class Session:
    """One end's state of one session: the nonces, the session key, this end's frame counter
    (from 0) and the guard of the other end's counters. ``max_duplicates``: retries the guard
    acknowledges again (the robot's 4; the host's 0, it never needs a reply twice)."""

    host_nonce: bytes
    robot_nonce: bytes
    key: bytes = field(repr=False)
    max_duplicates: int = 4
    counter: Counter = field(default_factory=Counter)
    guard: ReplayGuard = field(init=False)
    id: bytes = field(init=False)

    def __post_init__(self) -> None:
        self.guard = ReplayGuard(0, max_duplicates=self.max_duplicates)
        self.id = session_id(self.key)

    @classmethod
    def derive(cls, long_term_key: bytes, host_nonce: bytes, robot_nonce: bytes,
               max_duplicates: int = 4) -> Session:
        """The session of these nonces under ``long_term_key``."""
        return cls(host_nonce, robot_nonce, session_key(long_term_key, host_nonce, robot_nonce),
                   max_duplicates)
