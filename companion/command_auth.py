"""Who may command the vehicle over MQTT, checked by the companion itself whatever the broker lets through.

Two checks, in this order, on a command that has already parsed (``companion.commands``):

1. *The session.* A companion connected to its broker anonymously (no user name, no client certificate) cannot know
   that anyone publishing on its command topic was authenticated: it refuses every command, unless started with
   ``--mqtt-allow-anonymous-commands`` (a lab bench).
2. *The signature.* Without ``--command-key`` every command is refused as unsigned, whoever the session is, unless
   started with ``--mqtt-allow-unsigned-commands`` (a lab bench: then the broker's ACL alone decides who commands).
   With ``--command-key`` (the two flags contradict each other) the payload must be in the signed form of
   :mod:`mavframe.command_signature`, its HMAC right for the key and the topic, its ``ts`` within +-``window_s`` of
   this computer's clock, not before this process started (so nothing captured before a restart replays), and
   later than the last command accepted from the same ``sender``. The sender table is bounded: when full, senders
   whose last command has left the window are forgotten (a replay of theirs would be refused as stale); if none
   has, a new sender is refused.

A timestamp is consumed as soon as its signature checks, even if the command is then refused for another reason
(no ``force``, the rate limit): otherwise the same bytes could be replayed once the bucket refills.
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass, field
from typing import Any

from mavframe.command_signature import MAX_SENDER_LEN, SENDER_FIELD, SIG_FIELD, TS_FIELD, command_mac, split_signature

DEFAULT_WINDOW_S = 30.0
MAX_SENDERS = 256
UNSIGNED_WITHOUT_KEY = ("refused: this companion has no --command-key, so it cannot tell its operator's commands from "
                        "anyone's the broker lets through; start it with --command-key and sign (quadftc command "
                        "--command-key, docs/companion.md 'Signed commands') or, on a lab bench, "
                        "--mqtt-allow-unsigned-commands")


@dataclass(frozen=True)
class Refusal:
    reason: str  # anonymous, unsigned, bad_signature, stale, replayed, too_many_senders (a CommandCounters field)
    message: str


@dataclass
class CommandAuth:
    topic: str
    start_us: int  # this process's start, wall clock: no command signed before it is accepted
    anonymous: bool = False
    allow_anonymous: bool = False
    key: bytes | None = None
    allow_unsigned: bool = False  # without a key: obey unsigned commands (a lab bench), else refuse them all
    window_s: float = DEFAULT_WINDOW_S
    max_senders: int = MAX_SENDERS
    last_ts: dict[str, int] = field(default_factory=dict)  # sender -> ts of its last command accepted

    def __post_init__(self) -> None:
        if self.key is not None and self.allow_unsigned:
            raise ValueError("--command-key and --mqtt-allow-unsigned-commands contradict each other: with a key "
                             "every command must be signed")

    @property
    def session_trusted(self) -> bool:
        return self.allow_anonymous or not self.anonymous

    @property
    def commands_enabled(self) -> bool:
        return self.session_trusted and (self.key is not None or self.allow_unsigned)

    def check(self, payload: bytes, fields: dict[str, Any], now_us: int) -> Refusal | None:
        if not self.session_trusted:
            return Refusal("anonymous", "refused: this companion's MQTT session is anonymous, so anyone on the broker "
                                        "could command the vehicle; connect with a user name (mqtt://USER@host, "
                                        "--mqtt-password-file) or, on a lab bench, --mqtt-allow-anonymous-commands")
        if self.key is None:
            if self.allow_unsigned:
                return None
            return Refusal("unsigned", UNSIGNED_WITHOUT_KEY)
        parts = split_signature(payload)
        if parts is None:
            if SIG_FIELD in fields:
                return Refusal("bad_signature", "refused: the signature is not the payload's last member "
                                                '(,"sig":"<64 hex digits>"} at its very end)')
            return Refusal("unsigned", "refused: unsigned; this companion takes only commands signed with its "
                                       "--command-key (docs/companion.md, 'Signed commands')")
        body, mac = parts
        if not hmac.compare_digest(command_mac(self.key, self.topic, body), mac):
            return Refusal("bad_signature", f"refused: bad signature (another key, another topic than {self.topic}, "
                                            "or the command was changed)")
        ts, sender = fields.get(TS_FIELD), fields.get(SENDER_FIELD, "")
        if isinstance(ts, bool) or not isinstance(ts, int):
            return Refusal("bad_signature", f"refused: a signed command needs ts, integer microseconds since the "
                                            f"Unix epoch; got {ts!r}")
        if not isinstance(sender, str) or len(sender) > MAX_SENDER_LEN:
            return Refusal("bad_signature", f"refused: sender must be a string of at most {MAX_SENDER_LEN} "
                                            "characters")
        window_us = round(self.window_s * 1e6)
        if abs(ts - now_us) > window_us:
            return Refusal("stale", f"refused: ts is {(ts - now_us) / 1e6:+.3f} s from this computer's clock; "
                                    f"allowed +-{self.window_s:g} s (--command-window)")
        last = self.last_ts.get(sender)
        if ts <= (self.start_us if last is None else last):
            what = "this companion started" if last is None else f"sender {sender!r}'s last command"
            return Refusal("replayed", f"refused: replayed (ts not after {what})")
        if last is None and len(self.last_ts) >= self.max_senders:
            for s in [s for s, t in self.last_ts.items() if t < now_us - window_us]:
                del self.last_ts[s]
            if len(self.last_ts) >= self.max_senders:
                return Refusal("too_many_senders", f"refused: {self.max_senders} senders within the last "
                                                   f"{self.window_s:g} s; a new one must wait")
        self.last_ts[sender] = ts
        return None
