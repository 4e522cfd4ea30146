"""A test's MQTT client: paho-mqtt in its own thread, recording every message on quadftc/#."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

import time
from pathlib import Path
from typing import Any


class Subscriber:
    """A paho-mqtt client in its own thread that records every message on ``quadftc/#``, reconnecting by itself."""

    def __init__(self, port: int, ca: Path | None = None, username: str | None = None,
                 password: str | None = None) -> None:
        import threading

        import paho.mqtt.client as mqtt

        self.messages: list[tuple[float, str, bytes]] = []
        self.lock = threading.Lock()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=f"test-sub-{port}-{username}")
        if ca is not None:
            self.client.tls_set(ca_certs=str(ca))
        if username is not None:
            self.client.username_pw_set(username, password)
        self.subscribed = threading.Event()
        self.client.on_connect = lambda c, u, f, rc, p=None: c.subscribe("quadftc/#", qos=1)
        self.client.on_subscribe = lambda c, u, mid, rc, p=None: self.subscribed.set()
        self.client.on_message = self._on_message
        self.client.reconnect_delay_set(0.05, 0.5)
        self.client.connect("127.0.0.1", port, keepalive=5)
        self.client.loop_start()
        if not self.subscribed.wait(10.0):  # so no event published after this returns can be missed
            self.close()
            raise AssertionError(f"the test's MQTT subscriber could not subscribe on port {port} within 10 s")

    def _on_message(self, client: Any, userdata: Any, msg: Any) -> None:
        with self.lock:
            self.messages.append((time.monotonic(), msg.topic, bytes(msg.payload)))

    def publish(self, topic: str, payload: str | bytes, wait_s: float = 0.0) -> None:
        """QoS 1; with ``wait_s``, until the broker's PUBACK (bounded): the broker has then handled it."""
        info = self.client.publish(topic, payload, qos=1)
        if wait_s > 0:
            info.wait_for_publish(wait_s)
            assert info.is_published(), f"no PUBACK within {wait_s} s"

    def of(self, suffix: str, since: float = 0.0) -> list[tuple[float, dict[str, Any]]]:
        import json

        with self.lock:
            got = [(t, p) for t, topic, p in self.messages if topic.endswith(suffix) and t >= since]
        return [(t, json.loads(p)) for t, p in got]

    def events(self, name: str) -> list[dict[str, Any]]:
        return [e for _, e in self.of("/events") if e.get("event") == name]

    def wait(self, pred: Any, timeout: float, what: str) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            v = pred()
            if v:
                return v
            time.sleep(0.02)
        raise AssertionError(f"MQTT: timed out after {timeout} s waiting for {what}")

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()
