#!/usr/bin/env bash
# Headless MuJoCo rendering: EGL through Mesa (llvmpipe on a CPU), OSMesa as the fallback.
# Installs only what is missing, and only when running as root; otherwise prints what to install.
set -uo pipefail
pkgs=(libegl1 libgl1-mesa-dri libegl-mesa0 libosmesa6 libglib2.0-0)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -ne 0 ]; then
  echo "nerfaug: missing system packages for headless MuJoCo: ${missing[*]}" >&2
  echo "         install them with: sudo apt-get install -y ${missing[*]}" >&2
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq && apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
