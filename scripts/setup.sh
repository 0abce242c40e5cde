#!/usr/bin/env bash
# Installs every build dependency from Debian 12 packages (through sudo when
# not root) and builds dxct in Release into build/.
set -euo pipefail
cd "$(dirname "$0")/.."
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get update -qq
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
  ca-certificates g++ make cmake ninja-build pkg-config \
  libtorch-dev libopencv-dev libtbb-dev libboost-dev \
  nlohmann-json3-dev libcli11-dev libspdlog-dev libgtest-dev libbenchmark-dev libisal-dev libmatio-dev libhdf5-dev libtiff-dev \
  chromium
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release
cmake --build build -j "$(nproc)"
