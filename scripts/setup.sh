#!/usr/bin/env bash
# Installs what building and testing hairtool needs on a fresh Debian/Ubuntu machine:
# a C/C++ toolchain, cmake and ninja (manifold-rs builds manifold3d from vendored source),
# HDF5 (hdf5-metno links libhdf5), and pkg-config; the X11/GL client libraries that Blender's
# Python module (bpy, the Alembic check in scripts/test.sh) links, though it never opens a
# display. Safe to run again: it installs only what is missing. Needs root (or sudo) for apt-get.
set -euo pipefail
pkgs=(build-essential cmake ninja-build pkg-config libhdf5-dev python3-venv
  libgl1 libice6 libsm6 libx11-6 libxext6 libxfixes3 libxi6 libxkbcommon0 libxrender1)
missing=()
for p in "${pkgs[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi
command -v cargo >/dev/null || { echo "setup: cargo not found; install Rust from rustup.rs" >&2; exit 1; }
