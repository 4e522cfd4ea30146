"""``quadftc command``: one MQTT command to a companion, signed with its ``--command-key``."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys

from mavframe import signing_key
from quadftc.ground.mqtt_command import Broker, BrokerError, Signer, send_command

DESCRIPTION = (
    "Send one command to a companion over MQTT (quadftc/<system>/cmd, QoS 1) and wait for its answer on "
    "quadftc/<system>/events. COMMAND is the command's JSON object, e.g. '{\"cmd\":\"disarm\",\"force\":true}' "
    "(docs/companion.md, 'Commands'). With --command-key the command is signed as the companion's --command-key "
    "expects (a timestamp and an HMAC-SHA256). Prints the answer event; exit status 0 carried out, 1 refused (an "
    "error event, its reason printed), 3 no answer within --wait, 2 a bad flag or no broker."
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("json", metavar="COMMAND", help="the command, one JSON object")
    p.add_argument("--mqtt", required=True, metavar="URL", help="the broker: mqtt://[user:pass@]host[:port], mqtts://%(default).0s")
    p.add_argument("--mqtt-password-file", default=None, metavar="PATH",
                   help="the password: the first line of this file (with mqtt://USER@host)%(default).0s")
    p.add_argument("--mqtt-ca", default=None, metavar="PATH", help="CA certificate (turns TLS on)%(default).0s")
    p.add_argument("--system", type=int, default=1, metavar="ID", help="the vehicle's system id (the topic's)")
    p.add_argument("--command-key", default=None, metavar="KEY",
                   help="sign with this key: 64 hex digits, a passphrase or @FILE (the companion's --command-key)"
                        "%(default).0s")
    p.add_argument("--sender", default="quadftc", metavar="NAME",
                   help="the signer's name: the companion wants each sender's timestamps increasing")
    p.add_argument("--wait", type=float, default=5.0, metavar="S", help="wait this long for the answer; 0: do not")


def run(args: argparse.Namespace) -> int:
    def usage(message: str) -> int:
        print(f"quadftc command: {message}", file=sys.stderr)
        return 2

    try:
        command = json.loads(args.json)
    except ValueError as e:
        return usage(f"COMMAND is not JSON: {e}")
    if not isinstance(command, dict) or not isinstance(command.get("cmd"), str):
        return usage('COMMAND must be a JSON object with "cmd", e.g. {"cmd":"clear_fault"}')
    if not 1 <= args.system <= 255 or not args.wait >= 0:
        return usage("--system must be 1-255 and --wait >= 0")
    try:
        broker = Broker.from_url(args.mqtt, args.mqtt_password_file, args.mqtt_ca)
        signer = Signer(signing_key(args.command_key), args.sender) if args.command_key is not None else None
    except BrokerError as e:
        return usage(str(e))
    except ValueError as e:
        return usage(f"--command-key: {e}")
    try:
        answer = asyncio.run(send_command(broker, args.system, command, signer, args.wait))
    except ValueError as e:  # the signer's: the command already holds ts/sender/sig
        return usage(str(e))
    except Exception as e:  # aiomqtt.MqttError, OSError: no broker, refused at CONNECT
        return usage(f"broker {broker.host}:{broker.port}: {e}")
    if args.wait == 0:
        return 0
    if answer is None:
        print(f"quadftc command: no answer within {args.wait:g} s", file=sys.stderr)
        return 3
    print(json.dumps(answer))
    return 1 if answer.get("event") == "error" else 0
