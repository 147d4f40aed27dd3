#!/usr/bin/env bash
# Make a stand-in for the official python:3.11-slim-bookworm image from Debian packages, for an engine that can
# pull no image (no registry reachable): debootstrap a minimal bookworm with python3 from the mirror apt is
# configured with ($GRIDSWARM_DEBIAN_MIRROR if set), `docker import` it, and make it look like the official image
# where the build relies on it — a python3 with pip as /usr/local/bin/python3, pip configured the way this host's
# pip is (its CA bundle and index), so `pip install` inside a build reaches the index this machine uses.
#
#   docker/stand-in/make-base.sh [TAG]        default TAG: gridswarm-base:bookworm; prints TAG when done
#
# The root file system is cached as a tarball in $GRIDSWARM_BASE_CACHE (default /var/cache/gridswarm): the slow
# part (debootstrap, ~2.5 min) runs once per machine, the rest (seconds) once per engine. Needs root, docker and
# debootstrap (apt-get install docker.io debootstrap).
set -euo pipefail
tag="${1:-gridswarm-base:bookworm}"
cache="${GRIDSWARM_BASE_CACHE:-/var/cache/gridswarm}"
here="$(cd "$(dirname "$0")" && pwd)"
rootfs_tar="$cache/bookworm-minbase.tar"

if docker image inspect "$tag" >/dev/null 2>&1; then
    echo "$tag"
    exit 0
fi
for tool in docker debootstrap; do
    command -v "$tool" >/dev/null || { echo "make-base: $tool is missing: apt-get install docker.io debootstrap" >&2; exit 2; }
done

if [ ! -s "$rootfs_tar" ]; then
    mirror="$(apt-cache policy | awk '$3 ~ /^bookworm\/main$/ {print $2; exit}')"
    mirror="${GRIDSWARM_DEBIAN_MIRROR:-$mirror}"
    [ -n "$mirror" ] || { echo "make-base: apt knows no bookworm/main mirror; set GRIDSWARM_DEBIAN_MIRROR to one" >&2; exit 2; }
    mkdir -p "$cache"
    work="$(mktemp -d "$cache/rootfs.XXXXXX")"
    trap 'rm -rf "$work"' EXIT  # also when debootstrap fails
    echo "make-base: debootstrap bookworm from $mirror (once per machine, a few minutes)" >&2
    debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates bookworm "$work" "$mirror" \
        >"$cache/debootstrap.log" 2>&1 || { tail -20 "$cache/debootstrap.log" >&2; exit 1; }
    # What the official slim image leaves out too: package caches and lists, documentation, translations.
    rm -rf "$work"/var/cache/apt/archives/*.deb "$work"/var/cache/apt/*.bin "$work"/var/lib/apt/lists/* "$work"/usr/share/doc/* \
        "$work"/usr/share/man/* "$work"/usr/share/locale/* "$work"/usr/share/info/*
    tar -C "$work" --numeric-owner -cf "$rootfs_tar.part" .
    mv "$rootfs_tar.part" "$rootfs_tar"
    rm -rf "$work"
fi

context="$(mktemp -d)"
trap 'rm -rf "$context"' EXIT
cp "$here/Dockerfile" "$context/"
# This host's pip settings that matter inside a build: the CA bundle it trusts and its index (file:// indexes
# and find-links are folders of this machine, not reachable from a container).
pip_setting() { python3 -m pip config list 2>/dev/null | sed -n "s/^[^.]*\.$1='\(.*\)'$/\1/p" | head -1; }
cert="${PIP_CERT:-$(pip_setting cert)}"
index="${PIP_INDEX_URL:-$(pip_setting index-url)}"
if [ -n "$cert" ] && [ -f "$cert" ]; then cp "$cert" "$context/ca-bundle.crt"; else : >"$context/ca-bundle.crt"; fi
{
    echo "[global]"
    [ -s "$context/ca-bundle.crt" ] && echo "cert = /etc/ssl/certs/pip-ca-bundle.crt"
    case "$index" in http://* | https://*) echo "index-url = $index" ;; esac
} >"$context/pip.conf"
rootfs_tag="${tag%%:*}-rootfs:${tag#*:}"
docker import "$rootfs_tar" "$rootfs_tag" >/dev/null
docker build -q --build-arg ROOTFS="$rootfs_tag" -t "$tag" "$context" >/dev/null
echo "$tag"
