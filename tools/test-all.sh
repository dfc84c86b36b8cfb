#!/usr/bin/env bash
# The project's one test command: the Rust tests, then the Python package built with
# `pip install ./python` into a fresh virtual environment and its pytest suite (the package's
# tests and the ROS 2 example's logic). Needs cargo and python3 (>= 3.9) with venv and pip;
# maturin, NumPy and pytest come from PyPI.
#
#   tools/test-all.sh            # everything
#   tools/test-all.sh --python   # the Python part only (reuses the Rust build)
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD

# One target folder for the Rust tests and the extension, so the pip build reuses the
# dependencies the Rust tests compiled.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}"
# Never let the maturin build backend download a Rust toolchain of its own.
export MATURIN_NO_INSTALL_RUST=1

if [[ "${1:-}" != "--python" ]]; then
    cargo test --release
fi

venv="${CUNIFORM_VENV:-$CARGO_TARGET_DIR/py-venv}"
python3 -m venv "$venv"
py="$venv/bin/python"
"$py" -m pip install --quiet numpy pytest
t0=$(date +%s)
"$py" -m pip install --quiet --force-reinstall --no-deps ./python
echo "pip install ./python: $(( $(date +%s) - t0 )) s"

# Compare the Python errors with the CLI's where the binary was built.
if [[ -x "$CARGO_TARGET_DIR/release/cuniform" ]]; then
    export CUNIFORM_BIN="$CARGO_TARGET_DIR/release/cuniform"
fi
# Run from outside the source tree so the installed package (not python/pysrc) is imported;
# -p no:cacheprovider keeps pytest from writing a cache folder into the work tree.
export PYTHONDONTWRITEBYTECODE=1
cd "$CARGO_TARGET_DIR"
"$py" -m pytest -p no:cacheprovider -q "$root/python/tests" "$root/python/examples/ros2/tests"
