#!/usr/bin/env bash
# Installs the Debian packages listed in deploy/system-packages.txt, when run as root.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
pkgs=$(grep -v '^\s*#' "$here/system-packages.txt" | tr -s ' \n' ' ' || true)
[ -n "${pkgs// /}" ] || exit 0
if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
  echo "note: not root or no apt-get; system packages not installed: $pkgs" >&2
  exit 0
fi
missing=$(for p in $pkgs; do dpkg -s "$p" >/dev/null 2>&1 || echo "$p"; done)
[ -n "$missing" ] || exit 0
apt-get update -q
DEBIAN_FRONTEND=noninteractive apt-get install -y -q $missing
