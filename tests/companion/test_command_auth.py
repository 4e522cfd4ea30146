"""Signed MQTT commands without sockets: the signed form against an HMAC computed by openssl, and the companion's
checks (anonymous session, unsigned, bad signature, stale, replayed, the sender table's bound) one by one; the
ground's signer and command line; who may publish commands in docker/mosquitto.acl."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from companion.command_auth import CommandAuth
from companion.commands import CommandError, InjectFault, SetController, parse_command, parse_command_fields
from mavframe import signing_key
from mavframe.command_signature import sign_body, signature_valid, signed_command, split_signature

KEY = bytes(range(32))
TOPIC = "quadftc/1/cmd"
BODY = b'{"cmd":"disarm","force":true,"ts":1766400000000000,"sender":"ground"}'
# printf 'quadftc/1/cmd\n<BODY>' | openssl dgst -sha256 -mac HMAC -macopt hexkey:000102...1f
OPENSSL_MAC = "b53927d5355aa3732c3de02da9fe205f4bad16538dbd8418b23fe6dde363ccfd"
T0 = 1_766_400_000_000_000  # microseconds since the epoch


def test_the_signed_form_is_the_documented_one():
    signed = sign_body(KEY, TOPIC, BODY)
    assert signed == BODY[:-1] + b',"sig":"' + OPENSSL_MAC.encode() + b'"}'
    assert split_signature(signed) == (BODY, bytes.fromhex(OPENSSL_MAC))
    assert signature_valid(KEY, TOPIC, signed)
    # the same command from the helper, fields in the order given, then ts and sender
    assert signed_command(KEY, TOPIC, {"cmd": "disarm", "force": True}, T0, "ground") == signed
    # the key forms of --signing-key: 64 hex digits are the key itself
    assert signing_key(KEY.hex()) == KEY
    # the topic is signed: the same bytes are not valid for vehicle 2
    assert not signature_valid(KEY, "quadftc/2/cmd", signed)
    with pytest.raises(ValueError, match="signer sets"):
        signed_command(KEY, TOPIC, {"cmd": "disarm", "ts": 1}, T0)


def _auth(**kw) -> CommandAuth:
    return CommandAuth(TOPIC, start_us=T0 - 10_000_000, key=KEY, **kw)


def _check(auth: CommandAuth, payload: bytes, now_us: int = T0) -> str | None:
    _, _, fields = parse_command_fields(payload)
    r = auth.check(payload, fields, now_us)
    return None if r is None else r.reason


def test_unsigned_tampered_stale_and_replayed_commands_are_refused():
    auth = _auth()
    good = signed_command(KEY, TOPIC, {"cmd": "clear_fault"}, T0, "a")
    assert _check(auth, good) is None
    assert _check(auth, good) == "replayed"  # the same bytes again
    assert _check(auth, b'{"cmd":"clear_fault"}') == "unsigned"
    # changed after signing: force false -> true
    tampered = signed_command(KEY, TOPIC, {"cmd": "disarm", "force": False}, T0 + 1, "a").replace(b"false", b"true")
    assert _check(auth, tampered) == "bad_signature"
    other_key = signed_command(bytes(32), TOPIC, {"cmd": "clear_fault"}, T0 + 2, "a")
    assert _check(auth, other_key) == "bad_signature"
    # a "sig" that is not the last member is not the signed form
    moved = b'{"sig":"' + b"0" * 64 + b'","cmd":"clear_fault","ts":1}'
    assert _check(auth, moved) == "bad_signature"
    # ts: outside +-30 s of the clock; before this process started; not after the sender's last
    assert _check(auth, signed_command(KEY, TOPIC, {"cmd": "clear_fault"}, T0 + 30_000_001, "b")) == "stale"
    assert _check(auth, signed_command(KEY, TOPIC, {"cmd": "clear_fault"}, T0 - 30_000_001, "b")) == "stale"
    assert _check(auth, signed_command(KEY, TOPIC, {"cmd": "clear_fault"}, T0 - 10_000_000, "b")) == "replayed"
    assert _check(auth, signed_command(KEY, TOPIC, {"cmd": "clear_fault"}, T0 - 1, "a")) == "replayed"
    assert _check(auth, signed_command(KEY, TOPIC, {"cmd": "clear_fault"}, T0 + 5, "a")) is None
    # senders are separate streams: b's first command may be older than a's last
    assert _check(auth, signed_command(KEY, TOPIC, {"cmd": "clear_fault"}, T0 - 5, "b")) is None
    # a signed body without an integer ts
    assert _check(auth, sign_body(KEY, TOPIC, b'{"cmd":"clear_fault","ts":"now"}')) == "bad_signature"
    assert auth.last_ts == {"a": T0 + 5, "b": T0 - 5}


def test_the_sender_table_is_bounded_and_forgets_only_senders_out_of_the_window():
    auth = _auth(max_senders=2)
    assert _check(auth, signed_command(KEY, TOPIC, {"cmd": "clear_fault"}, T0, "a")) is None
    assert _check(auth, signed_command(KEY, TOPIC, {"cmd": "clear_fault"}, T0, "b")) is None
    assert _check(auth, signed_command(KEY, TOPIC, {"cmd": "clear_fault"}, T0, "c")) == "too_many_senders"
    # 31 s later a and b have left the window: c takes a place; a replay of a's old command is stale, not new
    later = T0 + 31_000_000
    assert _check(auth, signed_command(KEY, TOPIC, {"cmd": "clear_fault"}, T0, "a"), later) == "stale"
    assert _check(auth, signed_command(KEY, TOPIC, {"cmd": "clear_fault"}, later, "c"), later) is None
    assert set(auth.last_ts) == {"c"}


def test_an_anonymous_session_refuses_every_command_unless_allowed():
    payload = signed_command(KEY, TOPIC, {"cmd": "clear_fault"}, T0)
    assert _check(_auth(anonymous=True), payload) == "anonymous"  # signed or not
    assert _check(CommandAuth(TOPIC, T0, anonymous=True), b'{"cmd":"clear_fault"}') == "anonymous"
    assert _check(CommandAuth(TOPIC, T0, anonymous=True, allow_anonymous=True, allow_unsigned=True),
                  b'{"cmd":"clear_fault"}') is None
    # allowed anonymous, but no key and no opt-out: unsigned
    assert _check(CommandAuth(TOPIC, T0, anonymous=True, allow_anonymous=True), b'{"cmd":"clear_fault"}') == "unsigned"


def test_without_a_key_every_command_is_refused_unless_unsigned_ones_are_allowed():
    # an authenticated session is not enough: the broker may be misconfigured or taken
    plain, signed = b'{"cmd":"clear_fault"}', signed_command(KEY, TOPIC, {"cmd": "clear_fault"}, T0)
    auth = CommandAuth(TOPIC, T0)
    assert not auth.commands_enabled
    assert _check(auth, plain) == _check(auth, signed) == "unsigned"  # no key to check a signature with
    assert "--mqtt-allow-unsigned-commands" in auth.check(plain, {}, T0).message
    # the lab bench's opt-out: the broker's ACL alone decides
    bench = CommandAuth(TOPIC, T0, allow_unsigned=True)
    assert bench.commands_enabled and _check(bench, plain) is None
    # a key and the opt-out together contradict each other
    with pytest.raises(ValueError, match="contradict"):
        CommandAuth(TOPIC, T0, key=KEY, allow_unsigned=True)


def test_the_companion_refuses_a_key_with_the_unsigned_opt_out(capsys):
    from companion.cli import main

    assert main(["--mqtt", "mqtt://localhost", "--command-key", "k", "--mqtt-allow-unsigned-commands"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "contradict" in err[0], err


def test_force_is_parsed_for_the_dangerous_commands():
    assert parse_command('{"cmd":"inject_fault","motor":1,"gamma":0.3,"force":true}')[0] == \
        InjectFault(1, 0.3, None, force=True)
    assert parse_command('{"cmd":"set_controller","law":"pid","force":true}')[0] == SetController("pid", None, True)
    with pytest.raises(CommandError, match="must be true or false"):
        parse_command('{"cmd":"set_controller","law":"pid","force":1}')
    # the signature's fields are not the command's: no "unknown field"
    assert parse_command(json.dumps({"cmd": "clear_fault", "ts": 1, "sender": "x", "sig": "00"}))[0] is not None


def test_the_ground_signer_never_repeats_a_timestamp(monkeypatch):
    from quadftc.ground import mqtt_command

    monkeypatch.setattr(mqtt_command.time, "time_ns", lambda: T0 * 1000)  # a clock that stands still
    signer = mqtt_command.Signer(KEY, "ground")
    auth = _auth()
    for i in range(3):
        payload = signer.sign(TOPIC, {"cmd": "clear_fault", "id": i})
        assert json.loads(payload)["ts"] == T0 + i
        assert _check(auth, payload, T0) is None


@pytest.mark.parametrize(("argv", "names"), [
    (["--mqtt", "ftp://broker", '{"cmd":"clear_fault"}'], "--mqtt"),
    (["--mqtt", "mqtt://localhost", "{not json"], "COMMAND is not JSON"),
    (["--mqtt", "mqtt://localhost", '["disarm"]'], 'with "cmd"'),
    (["--mqtt", "mqtt://localhost", "--command-key", "@/nonexistent/key", '{"cmd":"clear_fault"}'],
     "--command-key: signing key file"),
    (["--mqtt", "mqtt://localhost", "--command-key", "k", '{"cmd":"clear_fault","ts":1}'], "signer sets"),
    (["--mqtt", "mqtt://localhost", "--mqtt-password-file", "/nonexistent/pw", '{"cmd":"clear_fault"}'],
     "--mqtt-password-file"),
])
def test_quadftc_command_refuses_bad_invocations_with_one_line(argv, names, capsys):
    from quadftc.cli import main

    assert main(["command", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("quadftc command: ") and names in err[0], err


def test_quadftc_fly_hands_its_companion_the_command_flags(tmp_path, monkeypatch):
    import argparse

    from quadftc.cli.fly import add_arguments, fly_options
    from quadftc.lab.scenario import ScenarioError

    p = argparse.ArgumentParser()
    add_arguments(p)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "command.key").write_text(KEY.hex() + "\n")
    args = p.parse_args(["--mqtt", "mqtt://127.0.0.1:1883", "--command-key", "@command.key",
                         "--mqtt-allow-anonymous-commands"])
    flags = fly_options(args, tmp_path / "out").companion_mqtt_flags
    # the key file by its absolute path: the companion may run in another directory
    assert flags == (f"--command-key=@{tmp_path / 'command.key'}", "--mqtt-allow-anonymous-commands")
    assert fly_options(p.parse_args(["--mqtt", "mqtt://h"]), tmp_path / "out").companion_mqtt_flags == ()
    with pytest.raises(ScenarioError, match="go to the companion fly starts"):
        fly_options(p.parse_args(["--command-key", "k"]), tmp_path / "out")  # no --mqtt
    unsigned = p.parse_args(["--mqtt", "mqtt://h", "--mqtt-allow-anonymous-commands", "--mqtt-allow-unsigned-commands"])
    assert fly_options(unsigned, tmp_path / "out").companion_mqtt_flags == ("--mqtt-allow-anonymous-commands",
                                                                           "--mqtt-allow-unsigned-commands")
    with pytest.raises(ScenarioError, match="go to the companion fly starts"):
        fly_options(p.parse_args(["--mqtt-allow-unsigned-commands"]), tmp_path / "out")  # no --mqtt
    with pytest.raises(ScenarioError, match="contradict"):
        fly_options(p.parse_args(["--mqtt", "mqtt://h", "--command-key", "k", "--mqtt-allow-unsigned-commands"]),
                    tmp_path / "out")
    with pytest.raises(ScenarioError, match="--command-key: signing key file"):
        fly_options(p.parse_args(["--mqtt", "mqtt://h", "--command-key", "@missing"]), tmp_path / "out")


def test_only_the_operator_may_publish_commands_in_the_acl():
    """docker/mosquitto.acl: the users that may write quadftc/<id>/cmd; no rule outside a user block (those would
    apply to anonymous clients) and no pattern rules."""
    writers, user = set(), None
    for raw in (Path(__file__).resolve().parents[2] / "docker" / "mosquitto.acl").read_text().splitlines():
        line = raw.split("#", 1)[0].split()
        if not line:
            continue
        if line[0] == "user":
            user = line[1]
            continue
        assert line[0] == "topic" and user is not None, raw
        access, pattern = (line[1], line[2]) if len(line) == 3 else ("readwrite", line[1])
        if access in ("write", "readwrite") and re.fullmatch(r"(quadftc|\+|#)/(\+|#|1)(/(cmd|#|\+))?|#", pattern):
            writers.add(user)
    assert writers == {"operator"}
