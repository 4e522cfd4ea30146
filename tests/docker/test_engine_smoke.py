"""The Docker side works end to end: an engine, the images, the project in its image, the broker between containers.

Needs root (scripts/docker-engine installs and starts dockerd when no engine answers). A missing engine is a
failure, not a skip.
"""

from __future__ import annotations

import json
import math
import time

import paho.mqtt.client as mqtt
import pytest
from docker_harness import (
    AUTH_INIT,
    BROKER_IMAGE,
    ENGINE_SCRIPT,
    MOSQUITTO_ACL,
    MOSQUITTO_CONF,
    PROJECT_IMAGE,
    MqttRecorder,
    Resources,
    connack,
    docker,
    run,
)

from support.ports import free_tcp_port

pytestmark = pytest.mark.docker

PROBE = r"""
import json, math, os, shutil, sys
import quadrotor, sitl_plant, companion, quadftc
from quadrotor import resources
from quadrotor.frames import wrap_pi
from quadrotor.jit import JIT_ENABLED
cache = os.environ["NUMBA_CACHE_DIR"]
wrapped = wrap_pi(1.5 * math.pi)  # compiled by numba, cached in NUMBA_CACHE_DIR as the non-root user
cached = sorted(n for _, _, files in os.walk(cache) for n in files if n.endswith(".nbi"))
print(json.dumps({
    "uid": os.getuid(),
    "python": list(sys.version_info[:2]),
    "packages": {m.__name__: m.__file__ for m in (quadrotor, sitl_plant, companion, quadftc)},
    "configs": str(resources.configs_dir()),
    "paper_airframe": (resources.configs_dir() / "airframes" / "paper.yaml").is_file(),
    "missions": str(resources.missions_dir()),
    "jit": JIT_ENABLED,
    "compiled": hasattr(wrap_pi, "signatures"),
    "wrapped": wrapped,
    "cached": cached,
    "scripts": {s: shutil.which(s) for s in ("sitl_plant", "companion", "quadftc")},
    "flights_writable": os.access("/flights", os.W_OK),
}))
"""


def test_engine_script_is_idempotent(docker_engine: None) -> None:
    first = run([str(ENGINE_SCRIPT), "start"], timeout=120)
    assert "engine answers" in first.stdout
    dockerds = run(["pgrep", "-x", "dockerd"], timeout=10).stdout.split()
    assert len(dockerds) == 1, f"one dockerd expected after a second start, found {dockerds}"
    assert run([str(ENGINE_SCRIPT), "status"], timeout=60).returncode == 0


def test_base_images_are_the_tags_the_dockerfile_and_compose_name(docker_images: None) -> None:
    for tag in ("python:3.11-slim", BROKER_IMAGE, PROJECT_IMAGE):
        docker("image", "inspect", tag, timeout=30)
    out = docker("run", "--rm", "python:3.11-slim", "sh", "-c",
                 "python --version && python3 --version && pip --version", timeout=60).stdout
    assert out.count("Python 3.11.") == 2, out
    assert "python 3.11" in out, out  # pip reports the interpreter it runs on


def test_project_image_runs_all_four_packages_as_non_root(docker_images: None,
                                                          docker_resources: Resources) -> None:
    out = docker("run", "--rm", "--label", docker_resources.label, PROJECT_IMAGE, "python", "-c", PROBE,
                 timeout=120).stdout
    info = json.loads(out.strip().splitlines()[-1])
    assert info["uid"] != 0
    assert info["python"] == [3, 11]
    for name, path in info["packages"].items():
        assert path.startswith("/opt/quadftc/venv/"), (name, path)
    assert info["configs"] == "/opt/quadftc/configs" and info["paper_airframe"]
    assert info["missions"] == "/opt/quadftc/missions"
    assert info["jit"] and info["compiled"]
    assert info["wrapped"] == pytest.approx(-math.pi / 2, abs=1e-12)  # 3pi/2 wraps to -pi/2 in (-pi, pi]
    assert any(n.startswith("frames.wrap_pi") for n in info["cached"]), info["cached"]
    for script, path in info["scripts"].items():
        assert path == f"/opt/quadftc/venv/bin/{script}", (script, path)
    assert info["flights_writable"]
    help_run = docker("run", "--rm", "--label", docker_resources.label, PROJECT_IMAGE, timeout=120)
    assert "usage: quadftc" in help_run.stdout


def _start_broker(res: Resources, network: str, *, with_config: bool, port: int | None = None) -> str:
    """The broker image; ``with_config``: as compose runs it, its credentials made first by docker/auth-init.sh in
    the same image (volumes named after the test, removed with its resources)."""
    name = res.name("broker")
    args = ["run", "-d", "--name", name, "--network", network, "--label", res.label]
    if with_config:
        auth, secrets = res.name("broker-auth"), res.name("secrets")
        docker("run", "--rm", "--label", res.label, "--entrypoint", "/bin/sh", "-v", f"{AUTH_INIT}:/init.sh:ro",
               "-v", f"{auth}:/auth", "-v", f"{secrets}:/secrets", BROKER_IMAGE, "/init.sh", timeout=60)
        args += ["-v", f"{MOSQUITTO_CONF}:/mosquitto/config/mosquitto.conf:ro",
                 "-v", f"{MOSQUITTO_ACL}:/mosquitto/config/quadftc.acl:ro", "-v", f"{auth}:/mosquitto/auth:ro"]
    if port is not None:
        args += ["-p", f"127.0.0.1:{port}:1883"]
    docker(*args, BROKER_IMAGE, timeout=60)
    return name


def _password(res: Resources, user: str) -> str:
    """A password auth-init.sh made: the operator's and viewer's from broker-auth, the companion's from secrets."""
    vol, path = ((res.name("secrets"), "/v/companion.pass") if user == "companion"
                 else (res.name("broker-auth"), f"/v/{user}.pass"))
    out = docker("run", "--rm", "--label", res.label, "--entrypoint", "cat", "-v", f"{vol}:/v:ro", BROKER_IMAGE,
                 path, timeout=60).stdout.strip()
    assert len(out) == 32, f"{user}: a generated password is 32 hex digits, got {len(out)} characters"
    return out


def test_broker_carries_mqtt_between_containers_and_the_host(docker_images: None,
                                                             docker_resources: Resources) -> None:
    """The compose broker's config: users from auth-init.sh, docker/mosquitto.acl. The project's aiomqtt as the
    companion publishes telemetry that a viewer on the host reads; an operator on the host commands, the companion
    user reads it in another container; anonymous clients are refused and a viewer's command goes nowhere."""
    res = docker_resources
    network = res.name("net")
    docker("network", "create", "--label", res.label, network, timeout=30)
    port = free_tcp_port()
    broker = _start_broker(res, network, with_config=True, port=port)
    pw = {u: _password(res, u) for u in ("companion", "operator", "viewer")}
    assert len(set(pw.values())) == 3

    sub = MqttRecorder(port, "quadftc/smoke/#", username="viewer", password=pw["viewer"])
    try:
        sub.connect(timeout_s=20)
        # The project's own MQTT client (aiomqtt, in the project image) publishes to the broker by its name on
        # the network; the host sees it through the published loopback port.
        publish = (
            "import asyncio, aiomqtt\n"
            "async def main():\n"
            f"    async with aiomqtt.Client('{broker}', 1883, username='companion',\n"
            f"                              password='{pw['companion']}') as c:\n"
            "        await c.publish('quadftc/smoke/telemetry', b'from-project-image', qos=1)\n"
            "asyncio.run(asyncio.wait_for(main(), 20))\n"
        )
        docker("run", "--rm", "--network", network, "--label", res.label, PROJECT_IMAGE, "python", "-c", publish,
               timeout=60)
        assert sub.arrived.wait(10), "the host subscriber got nothing"
        assert ("quadftc/smoke/telemetry", b"from-project-image") in sub.messages
    finally:
        sub.close()
    assert connack(port) == 135 and connack(port, "operator", "wrong") == 135  # not authorised

    # And the other way: the viewer's command is dropped, the operator's (retained) reaches the companion's user.
    for user, text in (("viewer", b"from-viewer"), ("operator", b"from-operator")):
        pub = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=f"smoke-pub-{user}-{port}")
        pub.username_pw_set(user, pw[user])
        pub.connect("127.0.0.1", port, keepalive=10)
        pub.loop_start()
        try:
            pub.publish("quadftc/smoke/cmd", text, qos=1, retain=True).wait_for_publish(timeout=10)
        finally:
            pub.loop_stop()
            pub.disconnect()
    got = docker("run", "--rm", "--network", network, "--label", res.label, BROKER_IMAGE,
                 "mosquitto_sub", "-h", broker, "-u", "companion", "-P", pw["companion"], "-t", "quadftc/smoke/cmd",
                 "-C", "1", "-W", "20", timeout=60)
    assert got.stdout.strip() == "from-operator"


def test_broker_without_the_compose_config_is_loopback_only(docker_images: None,
                                                             docker_resources: Resources) -> None:
    """Like the public eclipse-mosquitto:2, the stand-in refuses other hosts until a config names a listener;
    so the compose file's mounted mosquitto.conf is what lets the companion in, on either image."""
    res = docker_resources
    network = res.name("net")
    docker("network", "create", "--label", res.label, network, timeout=30)
    broker = _start_broker(res, network, with_config=False)
    # Inside the broker's own container (loopback) it answers: retry while it starts, bounded.
    for _ in range(50):
        local = docker("exec", broker, "mosquitto_pub", "-h", "localhost", "-t", "t", "-m", "x", timeout=30,
                       check=False)
        if local.returncode == 0:
            break
        time.sleep(0.2)
    assert local.returncode == 0, local.stderr
    remote = docker("run", "--rm", "--network", network, "--label", res.label, BROKER_IMAGE,
                    "mosquitto_pub", "-h", broker, "-t", "t", "-m", "x", timeout=60, check=False)
    assert remote.returncode != 0
    assert "refused" in (remote.stderr + remote.stdout).lower()
