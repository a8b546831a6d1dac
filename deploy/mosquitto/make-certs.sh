#!/usr/bin/env bash
# Make a private CA and a server certificate for the TLS listener under deploy/mosquitto/certs
# (git-ignored). Usage: make-certs.sh [DIR] [HOSTNAME]
set -euo pipefail
dir="${1:-$(dirname "$0")/certs}"; host="${2:-localhost}"
mkdir -p "$dir"; cd "$dir"
openssl req -x509 -newkey rsa:2048 -nodes -days 30 -subj "/CN=pegtwin test CA" \
  -keyout ca.key -out ca.crt 2>/dev/null
openssl req -newkey rsa:2048 -nodes -subj "/CN=$host" -keyout server.key -out server.csr 2>/dev/null
printf "subjectAltName=DNS:%s,DNS:localhost,IP:127.0.0.1\n" "$host" > san.ext
openssl x509 -req -in server.csr -CA ca.crt -CAkey ca.key -CAcreateserial -days 30 \
  -extfile san.ext -out server.crt 2>/dev/null
rm -f server.csr san.ext
chmod 644 server.key
echo "certificates in $dir"
