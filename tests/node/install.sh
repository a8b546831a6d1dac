#!/usr/bin/env bash
# Installs the node reference clients the tests drive (tests/node/node_modules, git-ignored).
set -euo pipefail
cd "$(dirname "$0")"
npm ci --no-audit --no-fund --loglevel=error
