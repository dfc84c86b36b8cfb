#!/usr/bin/env bash
# Print the import edges of src/ (top-level modules, upward imports, files) and check the
# cycle rules of tests/architecture.rs. The test file is compiled on its own with rustc, so
# this takes seconds and does not build the crate; `cargo test --test architecture` runs the
# same checks in CI.
#
# Usage: tools/module-deps.sh [test-name-filter]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
out="${CARGO_TARGET_DIR:-$root/target}/module-deps"
mkdir -p "$(dirname "$out")"
CARGO_MANIFEST_DIR="$root" rustc --edition 2021 --test -O "$root/tests/architecture.rs" -o "$out"
exec "$out" --nocapture --test-threads 1 "$@"
