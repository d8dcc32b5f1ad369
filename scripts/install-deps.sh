#!/usr/bin/env bash
# Installs the Debian 12 packages tessera needs, only those missing.
# Idempotent and quiet when everything is present.
#   scripts/install-deps.sh          build + test dependencies
#   scripts/install-deps.sh --bench  also the benchmark peers (PCL, CGAL, LIBSVM)
set -euo pipefail

pkgs=(
  build-essential cmake pkg-config
  libeigen3-dev libnanoflann-dev libtbb-dev libcli11-dev libfmt-dev
  nlohmann-json3-dev libgtest-dev libgmock-dev googletest libbenchmark-dev libpng-dev
  libsvm-dev  # test-only: the LIBSVM one-class SVM is an oracle for the kernel solver
)
for arg in "$@"; do
  case "$arg" in
    --bench) pkgs+=(libpcl-dev libcgal-dev libsvm-tools) ;;
    --fuzz) pkgs+=(clang libclang-rt-14-dev) ;;
    *) echo "install-deps.sh: unknown option '$arg' (use --bench or --fuzz)" >&2; exit 2 ;;
  esac
done

missing=()
for p in "${pkgs[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q '^install ok installed$'; then
    missing+=("$p")
  fi
done
[ ${#missing[@]} -eq 0 ] && exit 0

echo "install-deps.sh: installing ${missing[*]}" >&2
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
