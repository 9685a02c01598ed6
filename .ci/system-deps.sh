#!/usr/bin/env bash
# Installs the Debian packages the workstation needs, only when some are missing.
# EGL + Mesa: MuJoCo's offscreen camera rendering on the CPU (MUJOCO_GL=egl).
# --browser adds Debian's chromium for the browser tests (never `playwright install`: no CDN here).
set -euo pipefail
pkgs=(libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libosmesa6)
if [[ "${1:-}" == "--browser" ]]; then
  # espeak-ng: the voice tests speak their commands to the recogniser (issue 21), and the CLI's replies.
  pkgs+=(chromium fonts-liberation espeak-ng)
fi
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[[ ${#missing[@]} -eq 0 ]] && exit 0
echo "installing Debian packages: ${missing[*]}"
sudo=""
if [[ $(id -u) -ne 0 ]]; then
  command -v sudo >/dev/null || { echo "need root (or sudo) to install: ${missing[*]}" >&2; exit 1; }
  sudo="sudo"
fi
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
# --no-install-recommends: chromium's Recommends pull in ~100 packages (avahi, systemd, cups helpers).
$sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
