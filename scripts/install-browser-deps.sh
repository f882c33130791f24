#!/usr/bin/env bash
# Installs what the browser test (tests/browser_dashboard.rs) and the dashboard's type check
# (tests/dashboard_types.rs) need on Debian: Chromium, Node and npm from apt, then the npm
# packages pinned in tests/browser/package-lock.json (playwright-core, uPlot, TypeScript) with
# `npm ci`.
# Each step is skipped when what it installs is already there. No browser build is ever
# downloaded: playwright-core drives Debian's /usr/bin/chromium.
set -euo pipefail
cd "$(dirname "$0")/.."

missing=()
[ -x /usr/bin/chromium ] || missing+=(chromium)
command -v node >/dev/null 2>&1 || missing+=(nodejs)
command -v npm >/dev/null 2>&1 || missing+=(npm)

if [ ${#missing[@]} -gt 0 ]; then
    if ! command -v apt-get >/dev/null 2>&1; then
        echo "install-browser-deps: missing ${missing[*]} and no apt-get to install them with" >&2
        exit 1
    fi
    sudo=()
    [ "$(id -u)" -eq 0 ] || sudo=(sudo)
    echo "install-browser-deps: installing ${missing[*]} with apt-get"
    "${sudo[@]}" apt-get update -q
    DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

node_major=$(node -p 'process.versions.node.split(".")[0]')
if [ "$node_major" -lt 18 ]; then
    echo "install-browser-deps: Node $(node --version) is too old; playwright-core needs 18 or newer" >&2
    exit 1
fi

# npm ci again only when the lockfile changed since the last install.
browser=tests/browser
stamp="$browser/node_modules/.package-lock.json"
if [ ! -f "$stamp" ] || [ "$browser/package-lock.json" -nt "$stamp" ] || [ ! -d "$browser/node_modules/playwright-core" ] \
    || [ ! -d "$browser/node_modules/typescript" ]; then
    echo "install-browser-deps: npm ci in $browser"
    (cd "$browser" && npm ci --no-audit --no-fund)
fi
