#!/usr/bin/env bash
# Create (or reuse) the training virtual environment OUTSIDE the checkout and print its path on
# the last line of stdout.
#
#   venv = ${ADAPTIGRIP_VENV:-$HOME/.cache/adaptigrip/venv-<first 12 hex of sha256(requirements.txt)>}
#
# The requirements are installed only when the venv lacks them (a marker file holds the hash of
# the requirements it was built from), so a second call costs well under a second.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
req="$here/requirements.txt"
hash="$(sha256sum "$req" | cut -c1-12)"
venv="${ADAPTIGRIP_VENV:-$HOME/.cache/adaptigrip/venv-$hash}"
python="${PYTHON:-python3}"
marker="$venv/.adaptigrip-requirements-sha256"
full_hash="$(sha256sum "$req" | cut -d' ' -f1)"

if [[ ! -x "$venv/bin/python" ]]; then
    mkdir -p "$(dirname "$venv")"
    echo "setup_venv: creating $venv" >&2
    "$python" -m venv "$venv"
fi
if [[ ! -f "$marker" ]] || [[ "$(cat "$marker")" != "$full_hash" ]]; then
    echo "setup_venv: installing $req into $venv" >&2
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade pip >&2
    "$venv/bin/python" -m pip install --disable-pip-version-check -r "$req" >&2
    echo "$full_hash" > "$marker"
fi
echo "$venv"
