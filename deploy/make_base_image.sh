#!/usr/bin/env bash
# A Python 3.11 base image made from Debian's packages, for machines that reach a Debian mirror
# but no image registry (air-gapped labs): build the project's image on it with
#   docker build --build-arg BASE=armband-teleop-base:bookworm -f deploy/Dockerfile .
# Usage (root): deploy/make_base_image.sh [TAG] [MIRROR]
#   TAG     default armband-teleop-base:bookworm; an image already there is kept (--force: remake)
#   MIRROR  default: the first Debian archive of this machine's apt sources (/etc/apt)
# Needs debootstrap and docker; the image trusts this machine's CA bundle (a proxy's CA, if any).
# TELEOP_BASE_CACHE: a directory that keeps debootstrap's packages for the next time (default none).
set -euo pipefail
force=0
if [ "${1:-}" = "--force" ]; then force=1; shift; fi
tag=${1:-armband-teleop-base:bookworm}
mirror=${2:-}
suite=bookworm  # requirements.lock is compiled for Python 3.11, bookworm's

if [ $force = 0 ] && docker image inspect "$tag" >/dev/null 2>&1; then
  echo "base image $tag already there (--force to remake it)"
  exit 0
fi

# The machine's own Debian archive: deb822 .sources (URIs:) or one-line sources.list (deb URI ...).
apt_mirror() {
  local f
  for f in /etc/apt/sources.list.d/*.sources; do
    [ -e "$f" ] || continue
    awk '/^URIs:/ {u=$2} /^Suites:/ {for (i=2;i<=NF;i++) if ($i=="'$suite'") s=1}
         /^$/ {if (u && s) {print u; exit} u=""; s=0} END {if (u && s) print u}' "$f"
  done
  for f in /etc/apt/sources.list /etc/apt/sources.list.d/*.list; do
    [ -e "$f" ] || continue
    awk '$1=="deb" {sub(/^\[[^]]*\] */, "", $0); $0=$0; if ($3=="'$suite'") print $2}' "$f"
  done
}
[ -n "$mirror" ] || mirror=$(apt_mirror | head -n 1)
if [ -z "$mirror" ]; then
  echo "no Debian $suite archive in /etc/apt: give the mirror, $0 TAG MIRROR" >&2
  exit 1
fi
command -v debootstrap >/dev/null || { echo "debootstrap is not installed (apt-get install debootstrap)" >&2; exit 1; }

root=$(mktemp -d /tmp/teleop-base.XXXXXX)
trap 'rm -rf "$root"' EXIT
echo "debootstrap $suite from the machine's apt mirror into $root"
cache=()
if [ -n "${TELEOP_BASE_CACHE:-}" ]; then
  mkdir -p "$TELEOP_BASE_CACHE"
  cache=(--cache-dir="$(realpath "$TELEOP_BASE_CACHE")")  # debootstrap wants it absolute
fi
nice -n 5 debootstrap --variant=minbase --include=python3,python3-venv,python3-pip,ca-certificates \
  "${cache[@]}" "$suite" "$root" "$mirror" >"$root.log" 2>&1 || { tail -n 20 "$root.log" >&2; rm -f "$root.log"; exit 1; }
rm -f "$root.log"
rm -f "$root"/usr/lib/python3.*/EXTERNALLY-MANAGED  # the image's Python is ours: pip installs into it
ln -sf /usr/bin/python3 "$root/usr/local/bin/python"
ln -sf /usr/bin/pip3 "$root/usr/local/bin/pip"
cp /etc/ssl/certs/ca-certificates.crt "$root/etc/ssl/certs/ca-certificates.crt"
rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/*
# uv trusts only its own roots unless SSL_CERT_FILE names a bundle
tar -C "$root" -c . | docker import \
  --change 'ENV SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt' \
  --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
  --change 'CMD ["python3"]' - "$tag" >/dev/null
echo "made base image $tag"
