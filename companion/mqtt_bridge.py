"""MQTT telemetry, events and commands (aiomqtt against Mosquitto); optional, and never in the control loop's way.

The control loop only ever calls :meth:`MqttBridge.publish_telemetry` / :meth:`MqttBridge.publish_event`, which
put the payload in a bounded queue and return at once: telemetry keeps only the newest sample (older unsent ones
are dropped), events queue up to ``event_queue`` entries (the oldest are dropped beyond that). One task owns the
broker connection: it connects, subscribes to the command topic, publishes from the queues and, when the broker
goes away, drops telemetry and reconnects with exponential backoff (0.25 s doubling to 5 s). The broker's
last-will marks the companion offline on ``.../events`` if the connection dies.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import ssl
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import unquote, urlsplit

import aiomqtt
from paho.mqtt.packettypes import PacketTypes
from paho.mqtt.properties import Properties

log = logging.getLogger(__name__)

BACKOFF_MIN_S = 0.25
BACKOFF_MAX_S = 5.0
# Leaving the broker (the daemon stops): aiomqtt waits its operation timeout (5 s) for paho to report the
# disconnect, and a CI run once saw it not come; the daemon would outlive its SIGTERM. Wait this long at most.
DISCONNECT_WAIT_S = 0.5
# MQTT 5 CONNECT "Maximum Packet Size": the broker does not send this client a larger packet (it drops it), so a
# flood of oversized commands never reaches this process (a command is at most 4 KB, companion/commands.py).
MAX_PACKET = 16384


def _connect_properties() -> Properties:
    props = Properties(PacketTypes.CONNECT)
    props.MaximumPacketSize = MAX_PACKET
    return props


class MqttConfigError(ValueError):
    pass


@dataclass(frozen=True)
class MqttConfig:
    host: str
    port: int = 1883
    username: str | None = None
    password: str | None = None
    tls: bool = False
    ca_file: str | None = None
    cert_file: str | None = None
    key_file: str | None = None
    tls_insecure: bool = False
    client_id: str | None = None
    topic_prefix: str = "quadftc"
    event_queue: int = 256

    @classmethod
    def from_url(cls, url: str, password_file: str | None = None, **tls: Any) -> MqttConfig:
        """``mqtt://[user:pass@]host[:port]`` (1883) or ``mqtts://...`` (TLS, 8883); ``password_file``: the
        password is the first line of that file instead of in the URL (which a process list shows)."""
        parts = urlsplit(url)
        if parts.scheme not in ("mqtt", "mqtts"):
            raise MqttConfigError(f"MQTT URL {url!r}: scheme must be mqtt:// or mqtts://")
        if not parts.hostname:
            raise MqttConfigError(f"MQTT URL {url!r} has no host; expected mqtt://[user:pass@]host[:port]")
        try:
            port = parts.port
        except ValueError:
            raise MqttConfigError(f"MQTT URL {url!r}: port must be a number 1-65535") from None
        secure = parts.scheme == "mqtts" or bool(tls.get("ca_file") or tls.get("cert_file"))
        if (tls.get("cert_file") is None) != (tls.get("key_file") is None):
            raise MqttConfigError("--mqtt-cert and --mqtt-key go together")
        password = unquote(parts.password) if parts.password else None
        if password_file is not None:
            if password is not None:
                raise MqttConfigError("give the MQTT password in the URL or in --mqtt-password-file, not both")
            if not parts.username:
                raise MqttConfigError(f"--mqtt-password-file needs a user name in the URL (mqtt://USER@host); got "
                                      f"{url!r}")
            try:
                with open(password_file, encoding="utf-8") as f:
                    password = f.readline().rstrip("\r\n")
            except (OSError, UnicodeDecodeError) as e:
                raise MqttConfigError(f"--mqtt-password-file {password_file!r} cannot be read: "
                                      f"{getattr(e, 'strerror', None) or e}") from None
            if not password:
                raise MqttConfigError(f"--mqtt-password-file {password_file!r} is empty")
        return cls(host=parts.hostname, port=port or (8883 if secure else 1883),
                   username=unquote(parts.username) if parts.username else None,
                   password=password, tls=secure, **tls)

    @property
    def anonymous(self) -> bool:
        """The session names no one: no user name and no client certificate (Mosquitto can take either as the
        identity its ACL applies to)."""
        return self.username is None and self.cert_file is None

    def tls_context(self) -> ssl.SSLContext | None:
        if not self.tls:
            return None
        ctx = ssl.create_default_context(cafile=self.ca_file)
        if self.cert_file:
            ctx.load_cert_chain(self.cert_file, self.key_file)
        if self.tls_insecure:
            ctx.check_hostname = False
            ctx.verify_mode = ssl.CERT_NONE
        return ctx


@dataclass
class MqttStats:
    connects: int = 0
    connect_failures: int = 0
    telemetry_published: int = 0
    telemetry_dropped: int = 0
    events_published: int = 0
    events_dropped: int = 0
    commands_received: int = 0


class MqttBridge:
    def __init__(self, config: MqttConfig, system_id: int, on_command: Callable[[bytes], None]) -> None:
        self.config = config
        base = f"{config.topic_prefix}/{system_id}"
        self.topic_telemetry = f"{base}/telemetry"
        self.topic_events = f"{base}/events"
        self.topic_cmd = f"{base}/cmd"
        self.on_command = on_command
        self.stats = MqttStats()
        self.connected = False
        self._telemetry: bytes | None = None
        self._events: deque[bytes] = deque(maxlen=config.event_queue)
        self._wake = asyncio.Event()

    # ---------------------------------------------------------------- called from the control loop: never block
    def publish_telemetry(self, payload: dict[str, Any]) -> None:
        if not self.connected:
            self.stats.telemetry_dropped += 1
            return
        if self._telemetry is not None:
            self.stats.telemetry_dropped += 1
        self._telemetry = json.dumps(payload, allow_nan=False, separators=(",", ":")).encode()
        self._wake.set()

    def publish_event(self, payload: dict[str, Any]) -> None:
        if len(self._events) == self._events.maxlen:
            self.stats.events_dropped += 1
        self._events.append(json.dumps(payload, allow_nan=False, separators=(",", ":")).encode())
        self._wake.set()

    # ---------------------------------------------------------------- the connection task
    async def run(self) -> None:
        backoff = BACKOFF_MIN_S
        will = aiomqtt.Will(self.topic_events, json.dumps({"event": "offline", "wall_time": None}), qos=1)
        while True:
            cancelled = False
            try:
                async with aiomqtt.Client(self.config.host, self.config.port, username=self.config.username,
                                          password=self.config.password, identifier=self.config.client_id,
                                          tls_context=self.config.tls_context(), will=will, keepalive=10,
                                          timeout=5.0, protocol=aiomqtt.ProtocolVersion.V5,
                                          properties=_connect_properties()) as client:
                    self.connected = True
                    self.stats.connects += 1
                    backoff = BACKOFF_MIN_S
                    log.info("MQTT connected to %s:%d", self.config.host, self.config.port)
                    try:
                        await client.subscribe(self.topic_cmd, qos=1)
                        async with asyncio.TaskGroup() as tg:
                            tg.create_task(self._receive(client))
                            tg.create_task(self._send(client))
                    except asyncio.CancelledError:
                        cancelled = True
                        raise
                    finally:
                        client.timeout = DISCONNECT_WAIT_S  # bounds the wait for the disconnect in __aexit__
            except* aiomqtt.MqttError as eg:
                log.info("MQTT link down (%s); retrying in %.2f s", eg.exceptions[0], backoff)
            except* OSError as eg:
                log.info("MQTT link down (%s); retrying in %.2f s", eg.exceptions[0], backoff)
            finally:
                if self.connected:
                    self.connected = False
                else:
                    self.stats.connect_failures += 1
                self._telemetry = None
            if cancelled:
                # cancelled (the daemon stops) and the disconnect then failed: the MqttError raised on the way out
                # replaced the CancelledError, and reconnecting now would keep the daemon alive. (Not
                # Task.cancelling(): Python 3.11's TaskGroup leaves it raised after a child's error.)
                raise asyncio.CancelledError
            await asyncio.sleep(backoff)
            backoff = min(backoff * 2.0, BACKOFF_MAX_S)

    async def _receive(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            self.stats.commands_received += 1
            payload = message.payload
            data = payload if isinstance(payload, bytes) else str(payload).encode()
            try:
                self.on_command(data)
            except Exception:  # a command that trips the handler must not take the broker link down
                log.exception("MQTT command %r could not be handled", data[:200])

    async def _send(self, client: aiomqtt.Client) -> None:
        while True:
            await self._wake.wait()
            self._wake.clear()
            while True:
                # the newest telemetry sample goes out before each event: a queue of events (each a QoS 1 round
                # trip) must not hold telemetry back
                if self._telemetry is not None:
                    data, self._telemetry = self._telemetry, None
                    await client.publish(self.topic_telemetry, data, qos=0)
                    self.stats.telemetry_published += 1
                if not self._events:
                    break
                await client.publish(self.topic_events, self._events[0], qos=1)
                self._events.popleft()
                self.stats.events_published += 1

    async def flush(self, timeout_s: float = 1.0) -> None:
        """At shutdown: give queued events a moment to leave (bounded)."""
        deadline = time.monotonic() + timeout_s
        while self.connected and self._events and time.monotonic() < deadline:
            self._wake.set()
            with contextlib.suppress(asyncio.CancelledError):
                await asyncio.sleep(0.02)
