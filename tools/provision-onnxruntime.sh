#!/usr/bin/env bash
# Puts ONNX Runtime's shared library where adaptigrip looks for it:
#   ${ADAPTIGRIP_CACHE:-~/.cache/adaptigrip}/onnxruntime-1.31.1/libonnxruntime.so.1.31.1
# It comes from the PyPI wheel onnxruntime==1.31.1 (ort's own binary download is not
# reachable here); pip downloads the wheel and the library is extracted from it.
# Idempotent: does nothing when the library is already there.
set -euo pipefail
version=1.31.1
cache="${ADAPTIGRIP_CACHE:-$HOME/.cache/adaptigrip}"
dest="$cache/onnxruntime-$version"
lib="$dest/libonnxruntime.so.$version"
if [ -f "$lib" ]; then
  exit 0
fi
python=${PYTHON:-python3}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$python" -m pip download --quiet --no-deps --only-binary=:all: -d "$tmp" "onnxruntime==$version"
mkdir -p "$dest"
"$python" - "$tmp" "$dest" "$version" <<'PY'
import glob, os, sys, zipfile
tmp, dest, version = sys.argv[1:]
wheels = glob.glob(os.path.join(tmp, "onnxruntime-*.whl"))
if not wheels:
    sys.exit("no onnxruntime wheel downloaded")
name = f"onnxruntime/capi/libonnxruntime.so.{version}"
with zipfile.ZipFile(wheels[0]) as z:
    data = z.read(name)
path = os.path.join(dest, os.path.basename(name))
with open(path + ".part", "wb") as f:
    f.write(data)
os.replace(path + ".part", path)
PY
echo "ONNX Runtime $version: $lib"
