#!/usr/bin/env bash
# Builds the Python package's wheel (maturin, from crates/python) into target/wheels and
# installs it into a fresh virtual environment, target/python-venv, with the test
# requirements; prints that environment's path on the last line of stdout.
#
# maturin runs from its own cached environment:
#   ${ADAPTIGRIP_CACHE:-~/.cache/adaptigrip}/venv-maturin-<first 12 hex of sha256(requirements-build.txt)>
# Everything comes from PyPI and crates.io.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
crate="$root/crates/python"
cache="${ADAPTIGRIP_CACHE:-$HOME/.cache/adaptigrip}"
python="${PYTHON:-python3}"
build_req="$crate/requirements-build.txt"
build_venv="$cache/venv-maturin-$(sha256sum "$build_req" | cut -c1-12)"
if [[ ! -x "$build_venv/bin/maturin" ]]; then
    mkdir -p "$cache"
    echo "python-wheel: creating $build_venv" >&2
    rm -rf "$build_venv"
    "$python" -m venv "$build_venv"
    "$build_venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$build_req" >&2
fi
wheels="$root/target/wheels"
rm -f "$wheels"/adaptigrip-*.whl
# The interpreter the wheel is for is the one tests run on.
"$build_venv/bin/maturin" build --release --quiet --manifest-path "$crate/Cargo.toml" \
    --interpreter "$(command -v "$python")" --out "$wheels" >&2
wheel="$(ls "$wheels"/adaptigrip-*.whl)"
venv="$root/target/python-venv"
rm -rf "$venv"
"$python" -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$crate/requirements-test.txt" >&2
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps "$wheel" >&2
echo "python-wheel: $(basename "$wheel") installed in $venv" >&2
echo "$venv"
