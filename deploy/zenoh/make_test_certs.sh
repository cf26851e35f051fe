#!/bin/sh
# A throw-away CA and a router certificate for the TLS variant (tests, trials on a LAN).
# Usage: make_test_certs.sh OUTDIR [HOSTNAME...]   (default names: router localhost; 127.0.0.1 always)
# Writes OUTDIR/ca.pem (give it to every client), router.pem and router-key.pem (router only).
# For a real deployment use your organisation's CA; these certificates expire after 30 days.
set -eu
out=${1:?usage: make_test_certs.sh OUTDIR [HOSTNAME...]}
shift
[ $# -gt 0 ] || set -- router localhost
san="IP:127.0.0.1"
for host in "$@"; do san="$san,DNS:$host"; done
mkdir -p "$out"
umask 077
ec="-newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes"
openssl req -x509 $ec -days 30 -subj "/CN=armband-teleop test CA" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
  -keyout "$out/ca-key.pem" -out "$out/ca.pem" 2>/dev/null
openssl req $ec -subj "/CN=$1" -keyout "$out/router-key.pem" -out "$out/router.csr" 2>/dev/null
printf 'subjectAltName=%s\nbasicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth\n' \
  "$san" > "$out/router.ext"
openssl x509 -req -in "$out/router.csr" -CA "$out/ca.pem" -CAkey "$out/ca-key.pem" -CAcreateserial \
  -days 30 -extfile "$out/router.ext" -out "$out/router.pem" 2>/dev/null
rm -f "$out/router.csr" "$out/router.ext" "$out/ca.srl"
chmod 644 "$out/ca.pem" "$out/router.pem"
echo "wrote $out/ca.pem, $out/router.pem, $out/router-key.pem (names: $san)"
