#!/bin/sh
# As the official eclipse-mosquitto entrypoint: give /mosquitto to the broker's user, then run the command.
set -e
if [ "$(id -u)" = "0" ] && [ -d /mosquitto ]; then
    chown -R mosquitto:mosquitto /mosquitto 2>/dev/null || true  # a read-only mounted config stays as it is
fi
exec "$@"
