#!/usr/bin/env bash
# A base image equivalent to python:3.11-slim, built from Debian's own packages, for machines
# that cannot pull from the public image registry or whose HTTPS is re-signed by a proxy.
#
#   sudo docker/offline-base.sh [--ca-bundle FILE] [--tag NAME] [--mirror URL] [--force]
#   docker build -f docker/Dockerfile --build-arg BASE_IMAGE=hopeplan-base:bookworm -t hopeplan .
#
# Debian bookworm's python3 is 3.11, as in the public image. --ca-bundle puts FILE (a PEM
# bundle, e.g. the host's /etc/ssl/certs/ca-certificates.crt) in the image as its trusted
# roots, and pip and Python use it: the way behind a TLS-inspecting proxy. The image is built
# once and kept: an existing TAG is reused unless --force. Needs root, debootstrap and docker
# (Debian: apt-get install debootstrap docker.io); takes a minute or a few.
set -euo pipefail

tag="hopeplan-base:bookworm"
suite="bookworm"
mirror=""
ca_bundle=""
force=0

usage() { sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit "${1:-0}"; }
while [ $# -gt 0 ]; do
    case "$1" in
        --ca-bundle) ca_bundle="${2:?--ca-bundle needs a file}"; shift 2 ;;
        --tag) tag="${2:?--tag needs a name}"; shift 2 ;;
        --mirror) mirror="${2:?--mirror needs a URL}"; shift 2 ;;
        --force) force=1; shift ;;
        -h | --help) usage 0 ;;
        *) echo "offline-base.sh: unknown argument $1" >&2; usage 2 >&2 ;;
    esac
done

if [ -n "$ca_bundle" ] && [ ! -s "$ca_bundle" ]; then
    echo "offline-base.sh: --ca-bundle $ca_bundle is not a readable, non-empty file" >&2
    exit 1
fi
if [ "$force" = 0 ] && docker image inspect "$tag" > /dev/null 2>&1; then
    echo "offline-base.sh: $tag exists (use --force to build it again)"
    exit 0
fi
[ "$(id -u)" = 0 ] || { echo "offline-base.sh: debootstrap needs root" >&2; exit 1; }
command -v debootstrap > /dev/null || {
    echo "offline-base.sh: debootstrap is missing (apt-get install debootstrap)" >&2
    exit 1
}
if [ -z "$mirror" ]; then  # the machine's own Debian mirror (where it is Debian), else Debian's
    mirror=$(grep -hoE 'https?://[^ ]*/debian/?( |$)' /etc/apt/sources.list.d/*.sources \
        /etc/apt/sources.list 2> /dev/null | head -n1 | tr -d ' ') || true
    mirror="${mirror:-http://deb.debian.org/debian}"
fi

rootfs=$(mktemp -d /tmp/hopeplan-base.XXXXXX)
trap 'rm -rf --one-file-system "$rootfs"' EXIT
echo "offline-base.sh: debootstrap $suite from $mirror"
debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates,netbase \
    "$suite" "$rootfs" "$mirror" > "$rootfs.log" 2>&1 || {
    tail -n 20 "$rootfs.log" >&2
    exit 1
}
rm -f "$rootfs.log"
ln -sf python3 "$rootfs/usr/bin/python"
rm -rf "$rootfs"/var/cache/apt/archives/*.deb "$rootfs"/var/lib/apt/lists/*

changes=(--change 'ENV LANG=C.UTF-8' --change 'CMD ["python3"]')
if [ -n "$ca_bundle" ]; then
    install -m 0644 "$ca_bundle" "$rootfs/etc/ssl/certs/ca-certificates.crt"
    changes+=(--change 'ENV PIP_CERT=/etc/ssl/certs/ca-certificates.crt'
        --change 'ENV SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt')
fi
tar -C "$rootfs" -c . | docker import "${changes[@]}" - "$tag" > /dev/null
echo "offline-base.sh: built $tag ($(docker image inspect -f '{{.Size}}' "$tag" | numfmt --to=iec))"
