# quadftc as services: a Mosquitto broker, the plant (the simulated vehicle, a MAVLink autopilot), the companion
# (the controller) and a ground runner that uploads the mission, flies it, writes the flight directory to the
# `flights` volume and exits with the verdict (0 completed, 1 crashed, 2 could not fly).
#
#   docker compose -f docker/docker-compose.yml -p quadftc up --build --exit-code-from ground
#   GAMMA=0.3 CONTROLLER=pid docker compose -f docker/docker-compose.yml -p quadftc up --exit-code-from ground
#   docker compose -f docker/docker-compose.yml -p quadftc down --volumes      # also deletes the flights volume
#
# Secured by default: at its first start the broker makes the MQTT users (companion, operator, viewer) and the
# MAVLink signing key of the plant-companion link and the key MQTT commands are signed with (docker/auth-init.sh)
# into the broker-auth and secrets volumes; it refuses anonymous clients and applies docker/mosquitto.acl; plant and
# companion sign their link; the companion obeys only commands signed with the command key. An operator's password
# and the command key:
#   docker compose -f docker/docker-compose.yml -p quadftc exec broker cat /mosquitto/auth/operator.pass
#   docker compose -f docker/docker-compose.yml -p quadftc exec broker cat /secrets/command.key
#
# Compose Specification (no `version:` key): read by `docker compose` (v2) and by `docker-compose` 1.29+.
# Links as in PX4 SITL: the plant sends to the companion on UDP 14540 and to the ground station on UDP 14550
# and answers each peer where its packets come from. Every setting below is an environment variable with its
# default; docs/docker.md lists them.

x-quadftc: &quadftc
  image: ${QUADFTC_IMAGE:-quadftc:local}
  build:
    context: ..
    dockerfile: docker/Dockerfile
  # The image's user (uid 1000) by default; QUADFTC_USER="$(id -u):$(id -g)" writes a bind-mounted FLIGHTS
  # folder as you.
  user: ${QUADFTC_USER:-quadftc}
  # tini as PID 1: SIGTERM from `docker compose stop/down` reaches the daemon, which then closes cleanly.
  init: true
  environment:
    QUADFTC_JIT: ${QUADFTC_JIT:-1}

services:
  broker:
    image: eclipse-mosquitto:2
    # The credentials first (made once, then kept: docker/auth-init.sh, with the image's mosquitto_passwd), then
    # Mosquitto, which drops to its own user. Not a one-shot service of its own: `up --exit-code-from ground`
    # stops the stack when any container exits.
    entrypoint:
      - /bin/sh
      - -c
      - /bin/sh /quadftc/auth-init.sh && exec /usr/sbin/mosquitto -c /mosquitto/config/mosquitto.conf
    environment:
      AUTH_DIR: /mosquitto/auth
      SECRETS_DIR: /secrets
      MQTT_OPERATOR_PASSWORD: ${MQTT_OPERATOR_PASSWORD:-}
      MQTT_VIEWER_PASSWORD: ${MQTT_VIEWER_PASSWORD:-}
    volumes:
      # eclipse-mosquitto 2 listens on loopback only until a config names a listener.
      - ./mosquitto.conf:/mosquitto/config/mosquitto.conf:ro
      - ./mosquitto.acl:/mosquitto/config/quadftc.acl:ro
      - ./auth-init.sh:/quadftc/auth-init.sh:ro
      - broker-auth:/mosquitto/auth
      - secrets:/secrets
    # healthy once the secrets the companion and the plant read exist
    healthcheck:
      test: ["CMD-SHELL", "test -s /secrets/link.key && test -s /secrets/command.key && test -s /secrets/companion.pass"]
      interval: 1s
      timeout: 5s
      retries: 60
    ports:
      # MQTT for clients on the host (mosquitto_sub -p 1883 -t 'quadftc/#' -v); loopback only by default.
      - "${MQTT_BIND:-127.0.0.1}:${MQTT_PORT:-1883}:1883"

  companion:
    <<: *quadftc
    # sh only to create the records folder as the plant does: the companion checks its --record at start-up (a
    # path it cannot write is an error, not a record lost in flight), and it may start before the plant.
    command:
      - sh
      - -c
      - >-
        mkdir -p /flights/${FLIGHT:-flight}/records &&
        exec companion
        --connect udpin:0.0.0.0:14540
        --controller ${CONTROLLER:-cismc}
        --airframe ${AIRFRAME:-paper}
        --mqtt mqtt://companion@broker:1883
        --mqtt-password-file /secrets/companion.pass
        --signing-key @/secrets/link.key
        --command-key @/secrets/command.key
        --record /flights/${FLIGHT:-flight}/records/companion.csv
        ${COMPANION_ARGS:-}
    volumes:
      - ${FLIGHTS:-flights}:/flights
      - secrets:/secrets:ro
    depends_on:
      broker:
        condition: service_healthy

  ground:
    <<: *quadftc
    # The scenario flags are the ones the plant and companion were started with: they go into summary.json, and
    # the verdict is judged from the two daemons' full-rate records in the shared volume (exact, as simulate's).
    # It ends the flight with a forced disarm, not --connect's default landing: `up --exit-code-from ground` stops
    # the companion as soon as the ground exits, which would leave a landing vehicle to the plant's failsafe.
    # The records sit in records/ of the flight directory: `fly` clears plant.csv, companion.csv and plant.tlog
    # of --out when it starts, which here may be after the plant has opened them.
    command: >-
      quadftc fly
      --connect udpin:0.0.0.0:14550
      --controller ${CONTROLLER:-cismc}
      --airframe ${AIRFRAME:-paper}
      --fault-motor ${FAULT_MOTOR:-1}
      --gamma ${GAMMA:-0.15}
      --fault-time ${FAULT_TIME:-10}
      --${CLOCK:-lockstep}
      --heartbeat-timeout 60
      --plant-record /flights/${FLIGHT:-flight}/records/plant.csv
      --companion-record /flights/${FLIGHT:-flight}/records/companion.csv
      --out /flights/${FLIGHT:-flight}
      --end-action disarm
      --no-progress
      ${GROUND_ARGS:-}
    volumes:
      # A named volume by default; FLIGHTS=./flights (a path) bind-mounts a host folder instead.
      - ${FLIGHTS:-flights}:/flights

  plant:
    <<: *quadftc
    # sh only to create the folder the plant's record and tlog go into; exec leaves sitl_plant in charge.
    command:
      - sh
      - -c
      - >-
        mkdir -p /flights/${FLIGHT:-flight}/records &&
        exec sitl_plant
        --gcs udpout:ground:14550
        --gcs-listen udpin:0.0.0.0:18570
        --companion udpout:companion:14540
        --airframe ${AIRFRAME:-paper}
        --fault-motor ${FAULT_MOTOR:-1}
        --gamma ${GAMMA:-0.15}
        --fault-time ${FAULT_TIME:-10}
        --${CLOCK:-lockstep}
        --speed-factor ${SPEED_FACTOR:-0}
        --record /flights/${FLIGHT:-flight}/records/plant.csv
        --tlog /flights/${FLIGHT:-flight}/records/plant.tlog
        --companion-signing-key @/secrets/link.key
        ${PLANT_ARGS:-}
    volumes:
      - ${FLIGHTS:-flights}:/flights
      - secrets:/secrets:ro
    ports:
      # A ground station on the host (QGroundControl, MAVProxy, MAVSDK) connects to this port and is answered where
      # its packets come from (docs/ground-stations.md); loopback only by default.
      - "${GCS_BIND:-127.0.0.1}:${GCS_PORT:-18570}:18570/udp"
    # Started last: the names it sends to must resolve, and both peers must be listening.
    depends_on:
      - companion
      - ground

  # The campaign profile: a Dask scheduler and workers for `quadftc campaign --engine dask` (docs/campaigns.md).
  #   WORKER_THREADS=1 docker compose -f docker/docker-compose.yml -p quadftc --profile campaign up -d --scale worker=2 scheduler worker
  #   quadftc campaign SPEC.yaml --engine dask --scheduler tcp://127.0.0.1:8786
  scheduler:
    <<: *quadftc
    profiles: [campaign]
    command: dask scheduler --host 0.0.0.0 --port 8786 --no-dashboard
    ports:
      - "${DASK_BIND:-127.0.0.1}:${DASK_PORT:-8786}:8786"

  worker:
    <<: *quadftc
    profiles: [campaign]
    # One task at a time per worker: the batch kernel spreads a chunk over the cores itself (WORKER_THREADS of
    # them when set; several workers on one host should share the cores out).
    command:
      - sh
      - -c
      - >-
        if [ -n "$${WORKER_THREADS}" ]; then export NUMBA_NUM_THREADS=$${WORKER_THREADS}; fi;
        exec dask worker tcp://scheduler:8786 --nthreads 1 --no-dashboard
    environment:
      QUADFTC_JIT: ${QUADFTC_JIT:-1}
      WORKER_THREADS: ${WORKER_THREADS:-}
    depends_on:
      - scheduler

volumes:
  flights:
  broker-auth:
  secrets:
