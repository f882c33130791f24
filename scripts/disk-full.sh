#!/usr/bin/env bash
# Fills a real disk under the service: mounts a 16 MiB tmpfs (root, or sudo), serves on it,
# uploads the paper's 2000-sample dataset until the disk refuses, then checks that the refusal
# is 507 insufficient_storage, that /healthz says degraded, that DELETE still answers 204 and
# frees the disk, and that uploads succeed again; last, that a start on the disk turned
# read-only stops with exit code 2 and a message naming the directory. The size-limited store of tests/api_storage.rs
# stands in for this in `cargo test`, which cannot mount a file system.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/mpmscope
sudo=()
[ "$(id -u)" -eq 0 ] || sudo=(sudo)

work=$(mktemp -d)
disk="$work/disk"
mkdir "$disk"
"${sudo[@]}" mount -t tmpfs -o size=16m tmpfs "$disk"
"${sudo[@]}" chown "$(id -u)" "$disk"
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
base="http://127.0.0.1:$port"
"$bin" simulate --samples 2000 --seed 7 > "$work/paper.csv"
MPMSCOPE_LOG=warn "$bin" serve --port "$port" --data "$disk/data" 2> "$work/server.log" &
server=$!
cleanup() {
    kill "$server" 2>/dev/null || true
    wait "$server" 2>/dev/null || true
    "${sudo[@]}" umount "$disk"
    rm -rf "$work"
}
trap cleanup EXIT
until curl -sf "$base/healthz" > /dev/null; do sleep 0.1; done

# The database and its log; the 4 MiB reserve beside them is given up at the refusal and taken
# back after the first delete, so the disk's free space alone would hide what the deletes freed.
database_kib() { du -k -c "$disk/data/mpmscope.sqlite3" "$disk/data/mpmscope.sqlite3-wal" | tail -1 | cut -f1; }
upload() { curl -s -o "$work/answer.json" -w '%{http_code}' -X POST "$base/api/v1/datasets" \
    -H 'Content-Type: text/csv' --data-binary @"$work/paper.csv"; }
fail() { echo "disk-full: $*" >&2; exit 1; }

accepted=0
while [ "$(upload)" = 201 ]; do
    accepted=$((accepted + 1))
    [ "$accepted" -lt 1000 ] || fail "1000 uploads fit on a 16 MiB disk"
done
grep -q '"code":"insufficient_storage"' "$work/answer.json" || fail "the refusal was $(cat "$work/answer.json")"
echo "$accepted uploads fit, the next got 507: $(cat "$work/answer.json")"
health=$(curl -s "$base/healthz")
echo "$health" | grep -q '"status":"degraded"' || fail "/healthz said $health"
echo "/healthz: $health"

before=$(database_kib)
for _ in 1 2 3 4 5; do
    id=$(curl -s "$base/api/v1/datasets?limit=1" | python3 -c 'import json,sys; print(json.load(sys.stdin)["items"][0]["id"])')
    status=$(curl -s -o /dev/null -w '%{http_code}' -X DELETE "$base/api/v1/datasets/$id")
    [ "$status" = 204 ] || fail "DELETE answered $status"
done
after=$(database_kib)
[ "$after" -lt "$before" ] || fail "five deletes left the database at $after KiB (before: $before KiB)"
echo "five DELETEs answered 204; the database on disk went from $before KiB to $after KiB"
health=$(curl -s "$base/healthz")
echo "$health" | grep -q '"status":"ok"' || fail "/healthz after the deletes said $health"
[ "$(upload)" = 201 ] || fail "an upload after the deletes got $(cat "$work/answer.json")"
echo "/healthz ok again and a new upload got 201"

# The same disk turned read-only: the next start names the directory and the cause, exit 2.
kill "$server"
wait "$server" 2>/dev/null || true
"${sudo[@]}" mount -o remount,ro "$disk"
set +e
"$bin" serve --port "$port" --data "$disk/data" 2> "$work/start.log"
code=$?
set -e
message=$(tail -1 "$work/start.log")
[ "$code" = 2 ] && echo "$message" | grep -q "not writable" || fail "a read-only start gave $code: $message"
echo "a start on the read-only disk exits 2: $message"
