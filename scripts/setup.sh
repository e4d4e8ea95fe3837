#!/usr/bin/env bash
# Create the project's virtual environment on a fresh machine: Python 3.12, the renderer's system
# libraries (EGL/OSMesa from Debian's packages) where missing, and the package with its test extra.
set -euo pipefail
venv="${1:-.venv}"

find_python312() {
  local candidates=(python3.12 /usr/bin/python3.12 /usr/local/bin/python3.12)
  if command -v pyenv >/dev/null 2>&1; then
    candidates+=("$(pyenv root)"/versions/3.12*/bin/python3.12)
  fi
  candidates+=("$HOME"/.pyenv/versions/3.12*/bin/python3.12)
  for py in "${candidates[@]}"; do
    if "$py" -c 'import sys; assert sys.version_info[:2] == (3, 12)' >/dev/null 2>&1; then
      echo "$py"; return 0
    fi
  done
  return 1
}

install_render_libs() {
  # MuJoCo renders off-screen with EGL (MUJOCO_GL=egl); Mesa's software EGL needs these.
  if ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' && ldconfig -p 2>/dev/null | grep -q 'libOSMesa\|libGLX_mesa\|libEGL_mesa'; then
    return 0
  fi
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "Installing the renderer's system libraries (EGL, Mesa) with apt-get"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libosmesa6 >/dev/null
  else
    echo "warning: EGL/Mesa libraries not found; install libegl1 libegl-mesa0 libgl1-mesa-dri (Debian) for MuJoCo rendering" >&2
  fi
}

check_disk_space() {
  # torch's PyPI build with its CUDA libraries is most of the ~6.5 GB environment; pip holds the
  # downloaded wheels beside the unpacked files until it is done, so a first install needs more.
  local need_gb=${PATCHWAM_SETUP_FREE_GB:-10} parent free_kb
  "$venv/bin/python" -c 'import torch' >/dev/null 2>&1 && return 0
  parent=$(realpath -m "$venv")
  while [ ! -d "$parent" ]; do parent=$(dirname "$parent"); done
  free_kb=$(df -Pk "$parent" | awk 'NR==2 {print $4}')
  if [ -n "$free_kb" ] && [ "$free_kb" -lt $((need_gb * 1024 * 1024)) ]; then
    echo "error: installing the environment needs about ${need_gb} GB of free disk; $((free_kb / 1024 / 1024)) GB is free under $parent." >&2
    echo "Free some space (old virtual environments, clones or pip's cache: 'pip cache purge') and rerun." >&2
    exit 1
  fi
}

check_disk_space
if [ ! -x "$venv/bin/python" ]; then
  py=$(find_python312) || { echo "error: Python 3.12 not found. Install it (for example 'pyenv install 3.12') and retry." >&2; exit 1; }
  echo "Creating $venv with $py"
  "$py" -m venv "$venv"
fi
install_render_libs
"$venv/bin/python" -m pip install -q --upgrade pip
"$venv/bin/python" -m pip install -q -e '.[test]'
