#!/usr/bin/env bash
# Runs Schemathesis with every check against the served OpenAPI document: each operation is
# called with examples, boundary values and fuzzed requests generated from /openapi.json, and
# every answer must match the document (status, headers, content type, schema) and never be a
# 5xx. Builds the release binary, starts it on a free port with a temporary data directory and
# a token, installs a pinned Schemathesis into a venv under target/, and exits with
# Schemathesis's status. Extra arguments go to `schemathesis run` (e.g. `--max-examples 20`).
set -euo pipefail
cd "$(dirname "$0")/.."

SCHEMATHESIS_VERSION=4.32.5
venv=target/schemathesis-venv

cargo build --release --locked
if ! "$venv/bin/schemathesis" --version 2>/dev/null | grep -qx "schemathesis, version $SCHEMATHESIS_VERSION"; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet "schemathesis==$SCHEMATHESIS_VERSION"
fi

data=$(mktemp -d)
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
token="schemathesis-$(python3 -c 'import secrets; print(secrets.token_hex(8))')"
base="http://127.0.0.1:$port"
# Simulations it submits are real jobs: a small sample limit keeps each short, one worker
# leaves the other core to the fuzzer, and a long queue never answers 503 for being full.
MPMSCOPE_MAX_SAMPLES=5000 MPMSCOPE_WORKERS=1 MPMSCOPE_QUEUE=1000000 RUST_LOG=warn \
    target/release/mpmscope serve --host 127.0.0.1 --port "$port" --data "$data" --token "$token" \
    > "$data/server.log" 2>&1 &
server=$!
stop() {
    kill "$server" 2>/dev/null && wait "$server" 2>/dev/null || true
    if grep -q "panicked" "$data/server.log"; then
        echo "the server panicked:" >&2
        grep -A5 "panicked" "$data/server.log" >&2
    fi
    rm -rf "$data"
}
trap stop EXIT

for _ in $(seq 100); do
    curl -sf "$base/healthz" > /dev/null && break
    kill -0 "$server" 2>/dev/null || { cat "$data/server.log" >&2; exit 1; }
    sleep 0.1
done

# The token goes with every request, as a client of a server with a token sends it; the
# checks for ignored authentication send requests without it and with a wrong one.
status=0
"$venv/bin/schemathesis" --config-file scripts/schemathesis.toml run "$base/openapi.json" --checks all \
    --header "Authorization: Bearer $token" --workers 1 --seed 1 "$@" || status=$?
exit "$status"
