"""MQTT commands signed end to end: the one form the signer (``quadftc command``, or any other language) and the
companion agree on. docs/companion.md, "Signed commands", states it for implementers; this module is its only home.

A signed command is the command's JSON object with a timestamp ``ts`` (integer microseconds since the Unix epoch,
UTC) and optionally a ``sender`` name, serialised by the signer in any valid way (the *body*, UTF-8, ending with its
closing ``}``), then the signature appended as the object's last member::

    mac     = HMAC-SHA256(key, UTF-8(topic) || 0x0A || body)
    payload = body without its final "}"  ||  ',"sig":"'  ||  lowercase hex of mac  ||  '"}'

The bytes are signed as sent, so no JSON canonicalisation is needed (none agrees across languages on floats);
the topic is inside the MAC, so a command signed for one vehicle cannot be replayed to another. Stateless: the
replay window is the verifier's (``companion.command_auth``).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import re
from typing import Any

SIG_FIELD = "sig"
TS_FIELD = "ts"
SENDER_FIELD = "sender"
SIGNATURE_FIELDS = frozenset({SIG_FIELD, TS_FIELD, SENDER_FIELD})
MAX_SENDER_LEN = 64
# the signature as the payload's last member, nothing after the closing brace
_SUFFIX = re.compile(rb',"sig":"([0-9a-f]{64})"\}\Z')


def command_mac(key: bytes, topic: str, body: bytes) -> bytes:
    return hmac.new(key, topic.encode("utf-8") + b"\n" + body, hashlib.sha256).digest()


def sign_body(key: bytes, topic: str, body: bytes) -> bytes:
    """The payload for ``body`` (a JSON object's text ending with ``}``), signed for ``topic``."""
    if not body.endswith(b"}"):
        raise ValueError("a signed command's body must be a JSON object ending with '}'")
    return body[:-1] + b',"sig":"' + command_mac(key, topic, body).hex().encode() + b'"}'


def signed_command(key: bytes, topic: str, command: dict[str, Any], ts_us: int, sender: str = "") -> bytes:
    """``command`` (a dict such as ``{"cmd": "disarm", "force": True}``) with ``ts`` and ``sender``, signed."""
    if SIGNATURE_FIELDS & set(command):
        raise ValueError(f"the command already has {sorted(SIGNATURE_FIELDS & set(command))}: the signer sets those")
    fields: dict[str, Any] = {**command, TS_FIELD: int(ts_us)}
    if sender:
        fields[SENDER_FIELD] = sender
    return sign_body(key, topic, json.dumps(fields, separators=(",", ":"), allow_nan=False).encode())


def split_signature(payload: bytes) -> tuple[bytes, bytes] | None:
    """(body, mac) of a payload in the signed form; None if it does not end with the signature member."""
    m = _SUFFIX.search(payload)
    if m is None:
        return None
    return payload[:m.start()] + b"}", bytes.fromhex(m.group(1).decode())


def signature_valid(key: bytes, topic: str, payload: bytes) -> bool:
    parts = split_signature(payload)
    return parts is not None and hmac.compare_digest(command_mac(key, topic, parts[0]), parts[1])
