#!/usr/bin/env bash
# Installs what splatpose needs from Debian 12 packages, only what is missing.
# Idempotent and non-interactive; run as root or with sudo available.
#   --fuzz  also clang and its libFuzzer runtime (ci/fuzz.sh)
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config git ca-certificates
  libvulkan-dev mesa-vulkan-drivers vulkan-tools vulkan-validationlayers
  glslc glslang-tools spirv-tools
  libeigen3-dev libopencv-dev libglm-dev libopenimageio-dev openimageio-tools python3-imath
  colmap
  libgtest-dev libgmock-dev libbenchmark-dev nlohmann-json3-dev libcli11-dev libspdlog-dev libfmt-dev libsqlite3-dev
  libcpp-httplib-dev
)
[ "${1:-}" = --fuzz ] && packages+=(clang libclang-rt-14-dev)
# Node.js + npm convert the CNN weights (ci/fetch-weights.sh); any installed copy will do,
# Debian's packages only where none is on PATH.
command -v node >/dev/null || packages+=(nodejs)
command -v npm >/dev/null || packages+=(npm)

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "install-deps: need root or sudo to install: ${missing[*]}" >&2; exit 1; }
  SUDO="sudo"
fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
echo "install-deps: done"
