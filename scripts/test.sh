#!/usr/bin/env bash
# The one test command, on a fresh clone or a developer's machine: installs what the tests need and is
# missing (Blender and python3-numpy for the Blender import tests, Node for the Khronos glTF validator,
# pinned by tests/gltf-validator/package-lock.json), builds every target and runs the suite.
# Usage: scripts/test.sh [extra cargo test arguments]
#        scripts/test.sh --setup    (only the installs; .ci/run then builds and runs `cargo test --locked`)
set -euo pipefail
cd "$(dirname "$0")/.."
export DEBIAN_FRONTEND=noninteractive

need_apt=()
command -v blender >/dev/null || need_apt+=(blender)
dpkg -s python3-numpy >/dev/null 2>&1 || need_apt+=(python3-numpy)
command -v node >/dev/null || need_apt+=(nodejs npm)
if [ ${#need_apt[@]} -gt 0 ]; then
  sudo=()
  [ "$(id -u)" -eq 0 ] || sudo=(sudo)
  echo "installing ${need_apt[*]} (apt)" >&2
  "${sudo[@]}" apt-get update -qq
  "${sudo[@]}" apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi
npm ci --prefix tests/gltf-validator --no-audit --no-fund --loglevel=error
[ "${1:-}" = --setup ] && exit 0

cargo build --locked --all-targets
cargo test --locked "$@"
