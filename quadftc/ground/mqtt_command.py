"""The ground's side of the companion's MQTT commands: one command published on ``quadftc/<sysid>/cmd`` (QoS 1),
signed with the companion's ``--command-key`` when one is given (:mod:`mavframe.command_signature`, the form
docs/companion.md states), and the companion's answer to its ``id`` awaited on ``quadftc/<sysid>/events``."""

from __future__ import annotations

import asyncio
import json
import ssl
import time
import uuid
from dataclasses import dataclass
from typing import Any
from urllib.parse import unquote, urlsplit

import aiomqtt

from mavframe.command_signature import signed_command

# the event that says a command was carried out (docs/companion.md, "Events"); a refusal is an "error" event
ANSWER_EVENTS = {"inject_fault": "fault_injected", "clear_fault": "fault_cleared",
                 "set_controller": "controller_switched", "disarm": "disarm_requested"}


class BrokerError(ValueError):
    pass


@dataclass(frozen=True)
class Broker:
    host: str
    port: int
    username: str | None = None
    password: str | None = None
    ca_file: str | None = None
    tls: bool = False

    @classmethod
    def from_url(cls, url: str, password_file: str | None = None, ca_file: str | None = None) -> Broker:
        """``mqtt://[user[:pass]@]host[:port]`` or ``mqtts://``, as the companion's ``--mqtt`` takes it."""
        parts = urlsplit(url)
        if parts.scheme not in ("mqtt", "mqtts") or not parts.hostname:
            raise BrokerError(f"--mqtt {url!r}: expected mqtt://[user:pass@]host[:port] or mqtts://...")
        try:
            port = parts.port
        except ValueError:
            raise BrokerError(f"--mqtt {url!r}: port must be a number 1-65535") from None
        tls = parts.scheme == "mqtts" or ca_file is not None
        password = unquote(parts.password) if parts.password else None
        if password_file is not None:
            if password is not None or not parts.username:
                raise BrokerError("--mqtt-password-file goes with mqtt://USER@host (no password in the URL)")
            try:
                with open(password_file, encoding="utf-8") as f:
                    password = f.readline().rstrip("\r\n")
            except (OSError, UnicodeDecodeError) as e:
                raise BrokerError(f"--mqtt-password-file {password_file!r} cannot be read: "
                                  f"{getattr(e, 'strerror', None) or e}") from None
        return cls(parts.hostname, port or (8883 if tls else 1883),
                   unquote(parts.username) if parts.username else None, password, ca_file, tls)


class Signer:
    """Signs each command with a timestamp later than the previous one's (the companion refuses a sender's
    timestamp that does not increase)."""

    def __init__(self, key: bytes, sender: str = "") -> None:
        self.key, self.sender, self._last_us = key, sender, 0

    def sign(self, topic: str, command: dict[str, Any]) -> bytes:
        self._last_us = max(time.time_ns() // 1000, self._last_us + 1)
        return signed_command(self.key, topic, command, self._last_us, self.sender)


async def send_command(broker: Broker, system: int, command: dict[str, Any], signer: Signer | None = None,
                       wait_s: float = 5.0) -> dict[str, Any] | None:
    """Publish ``command`` (an ``id`` is added if it has none) and return the companion's answer event to that id
    (its ``ANSWER_EVENTS`` event, or an ``error``); None if none came within ``wait_s`` (0: do not wait)."""
    command = dict(command)
    ident = command.setdefault("id", f"quadftc-{uuid.uuid4().hex[:12]}")
    base = f"quadftc/{system}"
    payload = (signer.sign(f"{base}/cmd", command) if signer is not None
               else json.dumps(command, separators=(",", ":")).encode())
    tls = ssl.create_default_context(cafile=broker.ca_file) if broker.tls else None
    answer = ANSWER_EVENTS.get(str(command.get("cmd")))
    async with aiomqtt.Client(broker.host, broker.port, username=broker.username, password=broker.password,
                              tls_context=tls, timeout=5.0, protocol=aiomqtt.ProtocolVersion.V5) as client:
        if wait_s > 0:
            await client.subscribe(f"{base}/events", qos=1)  # before publishing: the answer cannot be missed
        await client.publish(f"{base}/cmd", payload, qos=1)
        if wait_s <= 0:
            return None
        try:
            async with asyncio.timeout(wait_s):
                async for message in client.messages:
                    try:
                        event = json.loads(bytes(message.payload))  # type: ignore[arg-type]
                    except (TypeError, ValueError):
                        continue
                    if isinstance(event, dict) and event.get("id") == ident \
                            and event.get("event") in (answer, "error"):
                        return event
        except TimeoutError:
            return None
    return None
