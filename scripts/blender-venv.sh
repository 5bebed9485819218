#!/usr/bin/env bash
# Creates (once) the Python venv with Blender as a module (`bpy` from PyPI, which pins its own
# numpy, hence a venv of its own) and prints its python path. tests/blender_abc.py runs in it:
# Blender's Alembic importer reads the .abc files hairtool writes. bpy's wheels need Python
# 3.11; the version is pinned so that CI imports with the same Blender every time.
set -euo pipefail
VENV=${BLENDER_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/hairtool/blender-venv}
BPY_VERSION=5.0.1
PY311=$(command -v python3.11 || command -v python3)
if [ ! -x "$VENV/bin/python" ] || ! "$VENV/bin/python" -c "import importlib.metadata as m; assert m.version('bpy') == '$BPY_VERSION'" 2>/dev/null; then
  "$PY311" -c 'import sys; assert sys.version_info[:2] == (3, 11), "bpy needs Python 3.11, found " + sys.version' >&2
  "$PY311" -m venv "$VENV" >&2
  "$VENV/bin/pip" install -q --upgrade pip >&2
  "$VENV/bin/pip" install -q "bpy==$BPY_VERSION" >&2
fi
echo "$VENV/bin/python"
