#!/usr/bin/env bash
# Installs the system library Open3D needs (libusb-1.0), via apt when run as root, and a C++
# compiler for the compiled CPU rasterizer where one is missing (optional: without it ovrecon
# warns once and uses its torch rasterizer).
set -euo pipefail
if ! command -v "${CXX:-c++}" >/dev/null && ! command -v g++ >/dev/null; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    echo "installing g++ (for the compiled CPU rasterizer) with apt-get" >&2
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq g++ >/dev/null \
      || echo "warning: could not install g++; the torch rasterizer will be used" >&2
  else
    echo "warning: no C++ compiler (sudo apt-get install g++); the torch rasterizer will be used" >&2
  fi
fi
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
