#!/usr/bin/env bash
# Set up ffdrake on a fresh Debian machine: system tools (Graphviz for diagrams, Chromium for the browser test),
# a virtual environment in .venv, and the package with its test, cluster, docs and pinocchio extras.
set -euo pipefail
cd "$(dirname "$0")/.."
if command -v apt-get >/dev/null 2>&1; then
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  missing=()
  command -v dot >/dev/null 2>&1 || missing+=(graphviz)
  command -v chromium >/dev/null 2>&1 || missing+=(chromium)
  if [ ${#missing[@]} -gt 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    $SUDO apt-get update -qq
    $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" fonts-dejavu-core >/dev/null
  fi
fi
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip uv
# uv installs what pip would, from the same package index, downloading and unpacking in parallel (pip stays in the
# venv: the wheel test builds with it)
.venv/bin/uv pip install -q --python .venv/bin/python --compile-bytecode -e '.[test,cluster,docs,pinocchio]'
# the package's own bytecode too (an editable install leaves it to the first import, which an environment with
# PYTHONDONTWRITEBYTECODE repeats in every process: the tests start dozens)
.venv/bin/python -m compileall -q ffdrake
echo "ffdrake set up in $(pwd)/.venv"
