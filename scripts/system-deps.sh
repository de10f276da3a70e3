#!/usr/bin/env bash
# Installs the system library Open3D needs (libusb-1.0), via apt when run as root.
set -euo pipefail
if ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  exit 0
fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
  echo "installing libusb-1.0-0 (needed by Open3D) with apt-get" >&2
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
else
  echo "ovrecon needs the system library libusb-1.0 for Open3D:" >&2
  echo "  sudo apt-get install libusb-1.0-0    (Debian/Ubuntu)" >&2
  exit 1
fi
