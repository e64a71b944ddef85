#!/usr/bin/env bash
# Create or reuse .venv at the repository root and install selgrasp with the extras named in $1
# (default "warp,sim,serve,dev,bench"). Installs the system libraries Open3D and headless MuJoCo rendering
# (OSMesa) need when they are missing.
# Debian, Python >= 3.11, run as root (or with sudo rights for apt-get). Sourced by run.sh and test.sh.
set -euo pipefail
extras=${1:-warp,sim,serve,dev,bench}
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"

missing=()
for pair in libusb-1.0.so.0:libusb-1.0-0 libGL.so.1:libgl1 libgomp.so.1:libgomp1 libOSMesa.so:libosmesa6; do
  ldconfig -p | grep -q "${pair%%:*}" || missing+=("${pair##*:}")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing system packages: ${missing[*]}"
  sudo_=""; [ "$(id -u)" -eq 0 ] || sudo_="sudo"
  $sudo_ apt-get update -qq && DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y -qq "${missing[@]}" >/dev/null
fi

python=${PYTHON:-python3}
"$python" -c 'import sys; sys.exit(sys.version_info < (3, 11))' || { echo "setup: needs Python >= 3.11"; exit 1; }
[ -x .venv/bin/python ] || "$python" -m venv .venv
# The file that marks selgrasp[$1] installed for this pyproject.toml.
stamp_for() { echo ".venv/.selgrasp-$(cat pyproject.toml | sha256sum | cut -c1-16)-${1//,/-}"; }
stamp=$(stamp_for "$extras")

# Room .venv takes, in MB (measured 2026-12-20, x86_64, Python 3.11): the core, then each extra. torch is
# the CUDA build (its nvidia libraries and triton included): the only torch with a working torchvision here.
declare -A venv_mb=([core]=1850 [warp]=410 [sim]=130 [dev]=50 [bench]=10 [meshes]=290 [ray]=260 [torch]=5450)
# Succeeds when selgrasp[$1] is installed or the disk under .venv has room for it (what .venv holds already
# counted, 1 GB spare); else says how much is missing. Also used by test.sh.
room_for() {
  [ -f "$(stamp_for "$1")" ] && return 0
  local need=${venv_mb[core]} extra have free
  for extra in ${1//,/ }; do need=$((need + ${venv_mb[$extra]:-0})); done
  have=$(du -sm .venv | cut -f1)
  free=$(df -Pm .venv | awk 'NR == 2 {print $4}')
  if [ $((need - have + 1000)) -gt "$free" ]; then
    echo "setup: selgrasp[$1] needs about $((need - have + 1000)) MB free under $root/.venv; the disk has $free MB"
    return 1
  fi
}

if [ ! -f "$stamp" ]; then
  room_for "$extras" || exit 1
  echo "setup: installing selgrasp[$extras] into .venv (first run: a few minutes)"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e ".[$extras]"
  touch "$stamp"
fi
export MUJOCO_GL=${MUJOCO_GL:-osmesa}
