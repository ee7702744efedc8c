#!/usr/bin/env bash
# Cross-compile the C++ library's tests for aarch64 (Debian's g++-aarch64-linux-gnu) and run
# them under qemu-user: the Γ evaluator (NEON copy of the kernel), the kinematics, the
# control step with its limits and its QP solver. The near field needs coal's C++ library, which has no
# aarch64 build here: it is left out (the Python extension then runs the near field in Python).
#
#   tools/aarch64_ctest.sh [BUILD_DIR]      # needs the venv (Eigen and proxsuite headers)
#
# Installs the cross compiler and qemu-user with apt-get when they are missing (as root).
set -euo pipefail
cd "$(dirname "$0")/.."
build="${1:-build/aarch64}"
py="${PYTHON:-.venv/bin/python}"
if ! command -v aarch64-linux-gnu-g++ >/dev/null || ! command -v qemu-aarch64 >/dev/null; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    (apt-get update -q && apt-get install -y -q g++-aarch64-linux-gnu qemu-user) >/dev/null
  else
    echo "aarch64: g++-aarch64-linux-gnu and qemu-user are needed (apt-get install as root)" >&2
    exit 1
  fi
fi
prefix="$("$py" -m cmeel cmake)"   # Eigen's and proxsuite's headers (header-only, any target)
cmake -S cpp -B "$build" -G Ninja \
  -DCMAKE_TOOLCHAIN_FILE="$PWD/cpp/cmake/aarch64-linux-gnu.cmake" \
  -DCMAKE_PREFIX_PATH="$prefix" -DMULTIARM_SCA_PROXSUITE_INCLUDE="$prefix/include" \
  -DMULTIARM_SCA_BUILD_NEARFIELD=OFF -DMULTIARM_SCA_BUILD_EXAMPLES=OFF \
  -DMULTIARM_SCA_BUILD_PYTHON=OFF >/dev/null
cmake --build "$build" --parallel 2
# the installed-package test configures a user project with the host's compiler: not for a
# cross build
ctest --test-dir "$build" --output-on-failure -E find_package
