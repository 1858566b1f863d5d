#!/usr/bin/env bash
# Create .venv with NumPy/SciPy, pyFM as published on PyPI (pyfmaps 1.3) and the readers the
# tests compare against. Idempotent: a stamp file records what was installed.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PKGS="numpy scipy pyfmaps==1.3.1 plyfile trimesh matplotlib pytest pycpd==2.0.0 robust_laplacian==1.1.0 pymanopt==2.2.1 snakemake==9.27.1"
if [ -f "$VENV/.stamp" ] && [ "$(cat "$VENV/.stamp")" = "$PKGS" ]; then exit 0; fi
python3 -m venv "$VENV"
"$VENV/bin/pip" install -q --disable-pip-version-check $PKGS
echo "$PKGS" > "$VENV/.stamp"
