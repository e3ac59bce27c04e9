#!/bin/sh
# vvcast image entrypoint: set up TLS, the access token and the TURN credentials in the data volume, then
# exec `vvcast serve` (every option also comes from its VVCAST_<OPTION> environment variable).
#
#   (no arguments) or options     -> vvcast serve [options]
#   serve [options]               -> vvcast serve [options]
#   any other command             -> run it as is (e.g. `vvcast replay ...`, `python3 -m server.stream.hwaccel`)
#
# Environment (docs/docker.md):
#   VVCAST_DATA_DIR      the volume (default /data): tls/, token, assets/, traces/
#   VVCAST_TLS           auto (default: use VVCAST_CERT/VVCAST_KEY if given, else a self-signed certificate
#                        made on first start in $VVCAST_DATA_DIR/tls) | off (plain http, e.g. behind a proxy)
#   VVCAST_TLS_NAMES     extra names for the self-signed certificate, comma separated (DNS names or IPs)
#   VVCAST_TOKEN         the access token; when unset, one is generated on first start and kept in
#                        $VVCAST_DATA_DIR/token (the log says where, never the token itself)
#   VVCAST_TURN_URLS     TURN URLs for clients behind NAT, comma separated (empty: no TURN); each session gets a
#                        time-limited credential for them, minted by the server from the TURN secret
#   VVCAST_TURN_SECRET_FILE  the secret shared with the turn service (default /turn-secret/secret, its own
#                        volume; made by whichever service starts first); VVCAST_TURN_SECRET instead of a file
#   VVCAST_ICE_SERVER    when set (or the old name VVCAST_ICE_SERVERS), passed to the server unchanged (the TURN
#                        variables above are then ignored)
set -eu

log() { echo "vvcast-entrypoint: $*" >&2; }
die() { echo "vvcast-entrypoint: ERROR: $*" >&2; exit 2; }

case "${1:-}" in
  "" | -*) ;;
  serve) shift ;;
  *) exec "$@" ;;
esac

DATA=${VVCAST_DATA_DIR:-/data}
[ -d "$DATA" ] && [ -w "$DATA" ] || die "data dir $DATA is missing or not writable by uid $(id -u) (mount a volume there)"
# a named volume is filled from the image of whichever service mounts it first (turn starts first): make sure
# the directories docs/docker.md names are there
mkdir -p "$DATA/assets" "$DATA/traces"
umask 077

# ------------------------------------------------------------------ TLS
scheme=https
case "${VVCAST_TLS:-auto}" in
  off)
    scheme=http
    unset VVCAST_CERT VVCAST_KEY ;;
  auto)
    if [ -n "${VVCAST_CERT:-}" ] || [ -n "${VVCAST_KEY:-}" ]; then
      [ -n "${VVCAST_CERT:-}" ] && [ -n "${VVCAST_KEY:-}" ] || die "set both VVCAST_CERT and VVCAST_KEY, or neither"
      [ -r "$VVCAST_CERT" ] || die "VVCAST_CERT=$VVCAST_CERT: no such readable file (is it mounted?)"
      [ -r "$VVCAST_KEY" ] || die "VVCAST_KEY=$VVCAST_KEY: no such readable file (is it mounted?)"
      log "TLS: using the mounted certificate $VVCAST_CERT"
    else
      VVCAST_CERT=$DATA/tls/cert.pem VVCAST_KEY=$DATA/tls/key.pem
      if [ ! -s "$VVCAST_CERT" ] || [ ! -s "$VVCAST_KEY" ]; then
        mkdir -p "$DATA/tls"
        san="DNS:localhost,IP:127.0.0.1,IP:::1,DNS:$(hostname)"
        old_ifs=$IFS; IFS=,
        for name in ${VVCAST_TLS_NAMES:-}; do
          [ -n "$name" ] || continue
          if printf '%s' "$name" | grep -Eq '^[0-9.]+$|:'; then san="$san,IP:$name"; else san="$san,DNS:$name"; fi
        done
        IFS=$old_ifs
        openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days 825 \
          -subj "/CN=vvcast self-signed" -addext "subjectAltName=$san" \
          -keyout "$VVCAST_KEY.tmp" -out "$VVCAST_CERT.tmp" 2>/dev/null || die "openssl could not make a certificate"
        mv "$VVCAST_KEY.tmp" "$VVCAST_KEY"; mv "$VVCAST_CERT.tmp" "$VVCAST_CERT"
        log "TLS: generated a self-signed certificate for $san in $DATA/tls (mount your own with VVCAST_CERT/VVCAST_KEY)"
      else
        log "TLS: using the certificate made earlier in $DATA/tls"
      fi
      export VVCAST_CERT VVCAST_KEY
    fi ;;
  *) die "VVCAST_TLS=${VVCAST_TLS}: expected auto or off" ;;
esac

# ------------------------------------------------------------------ token
# Read-or-create a secret file atomically: `ln` fails when another process made it first, and then we use theirs.
# Hex (192 bits): a secret that starts with '-' would be read as an option by `vvcast replay --token ...`.
# The temporary file has a random name: the turn service's process, in another container, may have our pid.
make_secret() {  # $1 = file; prints its content
  if [ ! -s "$1" ]; then
    mkdir -p "$(dirname "$1")"
    # a unique temporary name: $$ is the same PID in every container, and several containers share the volume
    tmp=$(mktemp "$(dirname "$1")/.$(basename "$1").XXXXXXXX")
    python3 -c 'import secrets; print(secrets.token_hex(24))' > "$tmp"
    ln "$tmp" "$1" 2>/dev/null || true
    rm -f "$tmp"
  fi
  cat "$1"
}
if [ -z "${VVCAST_TOKEN:-}" ]; then
  # The token itself is never logged (logs are shipped and kept): only where to read it.
  if [ -s "$DATA/token" ]; then
    VVCAST_TOKEN=$(cat "$DATA/token")
    log "token: using the one generated on first start, kept in $DATA/token"
  else
    VVCAST_TOKEN=$(make_secret "$DATA/token")
    log "token: generated one, kept in $DATA/token (set VVCAST_TOKEN to choose your own)"
  fi
  log "read it with: docker compose exec vvcast cat $DATA/token"
  log "open $scheme://localhost:${VVCAST_PORT:-8443}/?token=TOKEN (TOKEN: the content of $DATA/token)"
fi
export VVCAST_TOKEN

# ------------------------------------------------------------------ TURN -> ICE servers
# The URLs go to the server without credentials; the server mints a time-limited one per session from the shared
# secret (server/stream/turn_credentials.py). The secret is never in the environment of `vvcast serve` when it
# comes from the file, and never on a command line.
if [ -z "${VVCAST_ICE_SERVER:-}${VVCAST_ICE_SERVERS:-}" ] && [ -n "${VVCAST_TURN_URLS:-}" ]; then
  [ -z "${VVCAST_TURN_PASSWORD:-}" ] && [ -z "${VVCAST_TURN_USER:-}" ] \
    || die "VVCAST_TURN_USER/VVCAST_TURN_PASSWORD are gone: TURN credentials are minted per session from the shared secret (docs/docker.md)"
  if [ -z "${VVCAST_TURN_SECRET:-}" ]; then
    VVCAST_TURN_SECRET_FILE=${VVCAST_TURN_SECRET_FILE:-/turn-secret/secret}
    dir=$(dirname "$VVCAST_TURN_SECRET_FILE")
    { [ -d "$dir" ] && [ -w "$dir" ]; } || [ -s "$VVCAST_TURN_SECRET_FILE" ] \
      || die "TURN secret dir $dir is missing or not writable by uid $(id -u) (mount the turn secret's volume there)"
    make_secret "$VVCAST_TURN_SECRET_FILE" > /dev/null
    export VVCAST_TURN_SECRET_FILE
    where="the secret in $VVCAST_TURN_SECRET_FILE"
  else
    unset VVCAST_TURN_SECRET_FILE
    where="VVCAST_TURN_SECRET"
  fi
  VVCAST_ICE_SERVER=$(python3 -c 'import json, sys
urls = [u.strip() for u in sys.argv[1].split(",") if u.strip()]
print(json.dumps([{"urls": urls}]))' "$VVCAST_TURN_URLS")
  export VVCAST_ICE_SERVER
  log "ICE: TURN $VVCAST_TURN_URLS, a credential per session valid ${VVCAST_TURN_TTL_S:-3600} s, minted from $where"
fi

# for docker/healthcheck.py (HEALTHCHECK runs with the image's environment, not this script's)
echo "$scheme://127.0.0.1:${VVCAST_PORT:-8443}/healthz" > "${VVCAST_HEALTHZ_URL_FILE:-/tmp/vvcast-healthz-url}"
exec vvcast serve "$@"
