"""What stands between ``quadftc/<sysid>/cmd`` and the vehicle, after the broker's own authorisation: a token bucket
for the commands that act, and a second one for the ``error`` events that refusals produce.

A command that validates (:mod:`companion.commands`) and passes :mod:`companion.command_auth` still acts only
while the command bucket holds a token (``rate`` per second, up to ``burst`` at once); beyond it the command is
refused (``rate_limited``). Every refusal (malformed, unauthorised, unsigned, replayed, without the ``force`` it
needs, over the rate, the vehicle busy) is counted under its reason, and announced by an ``error`` event while the
event bucket allows; the ones it does not are counted as suppressed and the next event that goes out says how
many, so a flood costs the broker link a bounded number of events, not one per message.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class TokenBucket:
    rate: float  # tokens per second
    burst: float  # at most this many at once
    tokens: float = -1.0  # full at the first take
    t: float | None = None

    def take(self, now: float) -> bool:
        if self.t is None:
            self.tokens = self.burst
        else:
            self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


@dataclass
class CommandCounters:
    received: int = 0
    accepted: int = 0
    malformed: int = 0  # too long, too deeply nested, not JSON, not a known command, bad fields
    rate_limited: int = 0
    busy: int = 0  # a parameter command while too many are still waiting for the vehicle's confirmation
    # companion.command_auth's refusals, by reason
    anonymous: int = 0  # the companion's broker session is anonymous (no --mqtt-allow-anonymous-commands)
    unsigned: int = 0  # --command-key given, the command not signed
    bad_signature: int = 0  # signed with another key or for another topic, changed after signing, no integer ts
    stale: int = 0  # ts outside the window around this computer's clock
    replayed: int = 0  # ts not after the sender's last command (or before this process started)
    too_many_senders: int = 0
    needs_force: int = 0  # inject_fault, or set_controller in flight, without "force": true
    error_events: int = 0
    suppressed_events: int = 0


@dataclass
class CommandGate:
    rate: float = 10.0
    burst: float = 20.0
    event_rate: float = 5.0
    event_burst: float = 20.0
    counters: CommandCounters = field(default_factory=CommandCounters)
    _commands: TokenBucket = field(init=False)
    _events: TokenBucket = field(init=False)
    _unannounced: int = 0

    def __post_init__(self) -> None:
        self._commands = TokenBucket(self.rate, self.burst)
        self._events = TokenBucket(self.event_rate, self.event_burst)

    def admit(self, now: float) -> bool:
        """A valid command: may it act now?"""
        if self._commands.take(now):
            self.counters.accepted += 1
            return True
        self.counters.rate_limited += 1
        return False

    def announce(self, now: float) -> int | None:
        """A refusal: None if its event is to be suppressed, else how many were suppressed before it."""
        if self._events.take(now):
            n, self._unannounced = self._unannounced, 0
            self.counters.error_events += 1
            return n
        self._unannounced += 1
        self.counters.suppressed_events += 1
        return None
