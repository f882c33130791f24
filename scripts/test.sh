#!/usr/bin/env bash
# Runs every test of the project. Tests are compiled with optimisation ([profile.test]), since
# the hidden-effect tests run hundreds of closed loops.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-browser-deps.sh
cargo test --locked
