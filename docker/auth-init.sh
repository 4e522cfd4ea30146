#!/bin/sh
# The stack's credentials, made at its first start and kept in two volumes (nothing secret is in the repository):
#   broker-auth: passwd (Mosquitto's password file: users companion, operator, viewer), operator.pass, viewer.pass
#   secrets:     companion.pass (the companion's MQTT password), link.key (the MAVLink 2 signing key of the
#                plant-companion link, 64 hex digits), command.key (the key MQTT commands are signed with, the
#                companion's --command-key and quadftc command's, 64 hex digits)
# Run by the compose broker before Mosquitto starts (its image has mosquitto_passwd); AUTH_DIR and SECRETS_DIR say
# where the two volumes are mounted. What exists is kept, so a restart or a second `up` finds the same
# credentials; `down --volumes` deletes them. MQTT_OPERATOR_PASSWORD / MQTT_VIEWER_PASSWORD
# choose those two passwords instead of random ones (only when the files are made).
set -eu
umask 022
AUTH="${AUTH_DIR:-/auth}"
SECRETS="${SECRETS_DIR:-/secrets}"

random_hex() {  # $1 bytes from the kernel's CSPRNG, as hex
    od -An -tx1 -N"$1" /dev/urandom | tr -d ' \n'
}

if [ ! -s "$AUTH/passwd" ]; then
    tmp="$AUTH/passwd.new"
    : > "$tmp"
    for role in companion operator viewer; do
        case "$role" in
            operator) pw="${MQTT_OPERATOR_PASSWORD:-}" ;;
            viewer) pw="${MQTT_VIEWER_PASSWORD:-}" ;;
            *) pw="" ;;
        esac
        [ -n "$pw" ] || pw="$(random_hex 16)"
        mosquitto_passwd -b "$tmp" "$role" "$pw"
        if [ "$role" = companion ]; then
            printf '%s\n' "$pw" > "$SECRETS/companion.pass"
        else
            printf '%s\n' "$pw" > "$AUTH/$role.pass"
        fi
    done
    # Mosquitto reads it after dropping to its own user
    chown mosquitto:mosquitto "$tmp" 2>/dev/null || true
    chmod 0640 "$tmp"
    mv "$tmp" "$AUTH/passwd"
    echo "auth: MQTT users companion, operator, viewer created (passwords in the volumes)"
else
    echo "auth: MQTT password file kept"
fi

if [ ! -s "$SECRETS/link.key" ]; then
    random_hex 32 > "$SECRETS/link.key.new"
    echo >> "$SECRETS/link.key.new"
    mv "$SECRETS/link.key.new" "$SECRETS/link.key"
    echo "auth: MAVLink signing key for the companion link created"
else
    echo "auth: MAVLink signing key kept"
fi
if [ ! -s "$SECRETS/command.key" ]; then
    random_hex 32 > "$SECRETS/command.key.new"
    echo >> "$SECRETS/command.key.new"
    mv "$SECRETS/command.key.new" "$SECRETS/command.key"
    echo "auth: MQTT command signing key created"
else
    echo "auth: MQTT command signing key kept"
fi
# the quadftc services run as any uid (QUADFTC_USER): they must be able to read their secrets
chmod 0644 "$SECRETS/companion.pass" "$SECRETS/link.key" "$SECRETS/command.key"
