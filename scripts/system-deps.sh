#!/usr/bin/env bash
# Installs the system library Open3D needs (libusb-1.0), via apt when run as root, and a C++
# compiler for the compiled CPU rasterizer where one is missing (optional: without it ovrecon
# warns once and uses its torch rasterizer).
# With --browser (make test): also Debian's chromium, for the viewer's headless-browser test
# (optional: without it that test skips and says why).
set -euo pipefail
is_root_apt() { [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; }
if [ "${1:-}" = "--browser" ]; then
  if command -v chromium >/dev/null || command -v chromium-browser >/dev/null; then
    exit 0
  fi
  if is_root_apt; then
    echo "installing chromium (headless browser for the viewer test) with apt-get" >&2
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null \
      || echo "warning: could not install chromium; the viewer's browser test will skip" >&2
  else
    echo "warning: no chromium (sudo apt-get install chromium); the viewer's browser test will skip" >&2
  fi
  exit 0
fi
if ! command -v "${CXX:-c++}" >/dev/null && ! command -v g++ >/dev/null; then
  if is_root_apt; then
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
if is_root_apt; then
  echo "installing libusb-1.0-0 (needed by Open3D) with apt-get" >&2
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
else
  echo "ovrecon needs the system library libusb-1.0 for Open3D:" >&2
  echo "  sudo apt-get install libusb-1.0-0    (Debian/Ubuntu)" >&2
  exit 1
fi
