#!/bin/sh
# coturn for vvcast: long-term credentials from the environment, or a password generated on first start and
# shared with the vvcast service through the data volume ($VVCAST_DATA_DIR/turn/credentials).
#
#   VVCAST_TURN_USER (default vvcast), VVCAST_TURN_PASSWORD (default: the shared, generated one)
#   VVCAST_TURN_PORT (3478), VVCAST_TURN_MIN_PORT / VVCAST_TURN_MAX_PORT (relay ports, 49160-49200)
#   VVCAST_TURN_REALM (vvcast), VVCAST_TURN_EXTERNAL_IP (public[/private] address when the host is behind NAT,
#   as on most cloud VMs; coturn's --external-ip)
# Extra arguments are passed to turnserver.
set -eu
log() { echo "turn-entrypoint: $*" >&2; }
die() { echo "turn-entrypoint: ERROR: $*" >&2; exit 2; }

DATA=${VVCAST_DATA_DIR:-/data}
user=${VVCAST_TURN_USER:-vvcast}
password=${VVCAST_TURN_PASSWORD:-}
case "$user" in *:* | "") die "VVCAST_TURN_USER='$user': must be non-empty and have no ':'" ;; esac
if [ -z "$password" ]; then
  file=$DATA/turn/credentials
  [ -w "$DATA" ] || die "$DATA is not writable by uid $(id -u): mount the shared data volume there"
  umask 077
  mkdir -p "$DATA/turn"
  if [ ! -s "$file" ]; then  # atomic create: `ln` fails when the vvcast service made it first
    python3 -c 'import secrets; print(secrets.token_hex(24))' > "$file.$$"
    ln "$file.$$" "$file" 2>/dev/null || true
    rm -f "$file.$$"
    log "generated a TURN password in $file (shared with the vvcast service)"
  fi
  password=$(cat "$file")
fi
for v in VVCAST_TURN_PORT VVCAST_TURN_MIN_PORT VVCAST_TURN_MAX_PORT; do
  eval "value=\${$v}"
  case "$value" in '' | *[!0-9]*) die "$v='$value': expected a port number" ;; esac
done

set -- --listening-port="$VVCAST_TURN_PORT" --min-port="$VVCAST_TURN_MIN_PORT" --max-port="$VVCAST_TURN_MAX_PORT" \
  --realm="$VVCAST_TURN_REALM" --lt-cred-mech --user="$user:$password" --fingerprint \
  --no-cli --no-tls --no-dtls --no-multicast-peers --log-file=stdout --simple-log \
  --pidfile=/tmp/turnserver.pid ${VVCAST_TURN_EXTERNAL_IP:+--external-ip="$VVCAST_TURN_EXTERNAL_IP"} "$@"
log "coturn on port $VVCAST_TURN_PORT (relay $VVCAST_TURN_MIN_PORT-$VVCAST_TURN_MAX_PORT), user $user"
exec turnserver -c /dev/null "$@"
