#!/usr/bin/env bash
# Builds the Python package's wheel (maturin, into the renderer's own target directory so the
# renderer's compiled dependencies are reused), installs it into a fresh virtual environment,
# and runs its tests (they compare with target/release/gridtrace, which `cargo test --release`
# builds), the local Dask cluster's among them. .ci/run runs this after the Rust tests; docs/python.md shows the same steps.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="$PWD/target"
rm -rf target/pyenv target/wheels
python3 -m venv target/pyenv
target/pyenv/bin/pip install --quiet maturin==1.16.0 numpy==2.4.6 pytest==9.2.0 dask==2026.11.0 distributed==2026.11.0
target/pyenv/bin/maturin build --release --locked --manifest-path python/Cargo.toml -o target/wheels
target/pyenv/bin/pip install --quiet target/wheels/gridtrace-*.whl
target/pyenv/bin/python -m pytest -q python/tests
