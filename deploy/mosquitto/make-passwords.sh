#!/usr/bin/env bash
# Write deploy/mosquitto/passwd with one user per service. Passwords come from the environment
# (PEGTWIN_PW_SOLVER, ...) or are generated and printed once; the file is git-ignored.
set -euo pipefail
cd "$(dirname "$0")"
: > passwd
for svc in solver planner animator renderer gateway board; do  # board: sensors that publish observations
  var="PEGTWIN_PW_${svc^^}"
  pw="${!var:-$(head -c 18 /dev/urandom | base64 | tr -d '/+=')}"
  mosquitto_passwd -b passwd "$svc" "$pw"
  [ -n "${!var:-}" ] || echo "$svc: $pw"
done
chmod 600 passwd
