#!/usr/bin/env bash
# The project's test command: makes sure the software adapter (Mesa lavapipe
# through Vulkan) is present, then runs every test.
set -euo pipefail
cd "$(dirname "$0")/.."

have_lavapipe() {
  ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1 && ldconfig -p | grep -q 'libvulkan.so.1'
}

if ! have_lavapipe; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "test.sh: installing the software adapter (mesa-vulkan-drivers, libvulkan1)" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null
    apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers libvulkan1 >/dev/null
  else
    echo "test.sh: the kernel tests need Mesa's Vulkan software driver: run 'apt-get install mesa-vulkan-drivers libvulkan1' as root" >&2
    exit 1
  fi
fi
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"

cargo test --locked "$@"
