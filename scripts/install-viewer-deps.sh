#!/usr/bin/env bash
# Installs three.js for `tessera view` into viewer/node_modules from the npm registry,
# pinned by viewer/package-lock.json. Idempotent and quiet when it is already there.
# The viewer inlines three.js into each HTML file it writes, so nothing is fetched at view time.
set -euo pipefail
cd "$(dirname "$0")/../viewer"

want=$(sed -n 's/.*"three": *"\([0-9.]*\)".*/\1/p' package.json | head -1)
have=""
if [ -f node_modules/three/package.json ]; then
  have=$(sed -n 's/^ *"version": *"\([0-9.]*\)".*/\1/p' node_modules/three/package.json | head -1)
fi
if [ -n "$want" ] && [ "$have" = "$want" ] && [ -f node_modules/three/build/three.module.js ]; then
  exit 0
fi

if ! command -v npm >/dev/null 2>&1; then
  echo "install-viewer-deps.sh: npm not found; installing Debian's npm" >&2
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends npm >/dev/null
fi
echo "install-viewer-deps.sh: installing three@${want} into viewer/node_modules" >&2
npm ci --no-audit --no-fund --silent --ignore-scripts >/dev/null
