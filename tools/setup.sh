#!/usr/bin/env bash
# Create .venv (CPython 3.11, as bpy 5.0.1 requires) and install requirements.txt into it.
# Safe to re-run: an intact venv is kept and pip is silent when everything is satisfied.
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/.."

find_python() {
    local py
    for py in python3.11 python3; do
        if command -v "$py" >/dev/null 2>&1 &&
            "$py" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
            echo "$py"
            return 0
        fi
    done
    return 1
}

# A venv whose base interpreter moved or was upgraded still has .venv/bin/python but cannot run.
if ! .venv/bin/python -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' >/dev/null 2>&1; then
    if ! py="$(find_python)"; then
        echo "setup.sh: Python 3.11 is required (bpy 5.0.1 is built for CPython 3.11 only);" \
             "neither python3.11 nor python3 is 3.11" >&2
        exit 1
    fi
    echo "setup.sh: creating .venv with $("$py" --version 2>&1)"
    "$py" -m venv --clear .venv
fi

PIP_DISABLE_PIP_VERSION_CHECK=1 .venv/bin/python -m pip install -q --root-user-action=ignore \
    -r requirements.txt
