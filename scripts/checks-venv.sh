#!/usr/bin/env bash
# Creates (once) the Python venv with the independent readers the acceptance checks use
# (numpy, h5py, safetensors, plyfile, trimesh, libigl, usd-core, ...) and prints its python path.
# manifold3d is pinned to 3.5.5, the version the synth speed goal was measured with: 4.0
# merges coplanar triangles in the union (246 238 instead of 655 888 faces on wavy_10k), which
# changes the peer's surface count and its timings (docs/synth.md).
set -euo pipefail
VENV=${CHECKS_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/hairtool/checks-venv}
if [ ! -x "$VENV/bin/python" ] || ! "$VENV/bin/python" -c "import h5py, safetensors, plyfile, trimesh, igl, pxr, manifold3d, sklearn, skimage, scipy, importlib.metadata as m; assert m.version('manifold3d') == '3.5.5'" 2>/dev/null; then
  python3 -m venv "$VENV" >&2
  "$VENV/bin/pip" install -q --upgrade pip >&2
  "$VENV/bin/pip" install -q numpy scipy scikit-image scikit-learn trimesh "manifold3d==3.5.5" libigl h5py safetensors plyfile usd-core >&2
fi
echo "$VENV/bin/python"
