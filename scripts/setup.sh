#!/usr/bin/env bash
# Idempotent set-up: system Vulkan (Mesa lavapipe >= 23.1) + libusb, then .venv with the project.
# A second run changes nothing and takes a few seconds.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
VENV="$ROOT/.venv"
STAMP="$VENV/.polarnet-ms-installed"

need_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }

mesa_version() {  # prints the installed mesa-vulkan-drivers version, or nothing
  dpkg-query -W -f='${Status} ${Version}\n' mesa-vulkan-drivers 2>/dev/null \
    | awk '$3=="installed"{print $4}' || true
}

system_packages() {
  local codename; codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-}")
  # tcmalloc keeps PyTorch's large CPU buffers between training steps (polarnet_ms/allocator.py);
  # Debian 13 renamed the package in its 64-bit time_t transition (libtcmalloc-minimal4t64).
  local tcmalloc=libtcmalloc-minimal4
  if [ "$codename" != "bookworm" ]; then
    tcmalloc=libtcmalloc-minimal4t64
    if ! apt-cache show "$tcmalloc" >/dev/null 2>&1 && apt-cache show libtcmalloc-minimal4 >/dev/null 2>&1; then
      tcmalloc=libtcmalloc-minimal4
    fi
  fi
  # python3-venv: stock Debian's python3 cannot make a venv without it
  local pkgs="mesa-vulkan-drivers libvulkan1 libusb-1.0-0 libegl1 libgl1 python3-venv $tcmalloc"
  local missing=""
  for p in $pkgs; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing="$missing $p"
  done
  local mv; mv=$(mesa_version)
  if [ -z "$missing" ] && [ -n "$mv" ] && dpkg --compare-versions "$mv" ge 23.1; then
    return 0
  fi
  echo "[setup] installing system packages:${missing:- mesa-vulkan-drivers (upgrade from $mv)} on Debian ${codename}"
  if [ "$codename" = "bookworm" ]; then
    # Debian 12 ships Mesa 22.3, whose lavapipe lacks descriptor indexing: use bookworm-backports.
    if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
      echo "deb http://deb.debian.org/debian bookworm-backports main" \
        | need_root tee /etc/apt/sources.list.d/polarnet-ms-backports.list >/dev/null
    fi
    need_root apt-get update -qq
    need_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -t bookworm-backports \
      mesa-vulkan-drivers libvulkan1 >/dev/null
    need_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 libegl1 libgl1 python3-venv $tcmalloc >/dev/null
  else
    need_root apt-get update -qq
    need_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $pkgs >/dev/null
  fi
  mv=$(mesa_version)
  if ! dpkg --compare-versions "${mv:-0}" ge 23.1; then
    echo "[setup] error: Mesa lavapipe ${mv:-missing} is older than 23.1; install mesa-vulkan-drivers >= 23.1" >&2
    exit 1
  fi
}

python_env() {
  local want; want=$(sha256sum pyproject.toml | cut -c1-16)
  if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ]; then return 0; fi
  echo "[setup] creating $VENV and installing polarnet-ms (a few minutes the first time)"
  [ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null
  # torch first, pinned, so that no dependency pulls another version. From PyPI this is the CUDA build
  # (it runs on a CPU too, with several GB of nvidia-* libraries); pip takes a CPU wheel instead where
  # its configuration offers one (a local wheel directory, a mirror of PyTorch's CPU index) or where
  # TORCH_INDEX_URL names an index that has it (e.g. PyTorch's CPU index).
  "$VENV/bin/python" -m pip install -q "torch==2.13.0" ${TORCH_INDEX_URL:+--index-url "$TORCH_INDEX_URL"}
  "$VENV/bin/python" -m pip install -q -e ".[dev]"
  echo "$want" > "$STAMP"
}

system_packages
python_env
