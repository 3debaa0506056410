#!/usr/bin/env bash
# Builds the sdist, then a wheel from it in a fresh virtual environment away from the source
# tree (pip's isolated build: maturin from PyPI, the Rust toolchain of this machine), so that a
# missing file in the sdist fails here rather than on a user's machine.
set -euo pipefail
python=${1:-python3}
maturin=${2:?maturin}
out=$(mkdir -p "${3:-dist/from-sdist}" && cd "${3:-dist/from-sdist}" && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$maturin" sdist -o "$work/sdist" 2>&1 | tail -1
sdist=$(ls "$work"/sdist/kinred_rs-*.tar.gz)
tar tzf "$sdist" > "$work/contents"  # (not piped into grep -q: tar would die of SIGPIPE under pipefail)
grep -qx "kinred_rs-[0-9.]*/LICENSE" "$work/contents" || { echo "the sdist has no LICENSE" >&2; exit 1; }
echo "== building a wheel from $(basename "$sdist") in $work"
"$python" -m venv "$work/venv"
"$work/venv/bin/pip" install -q --upgrade pip
(cd "$work" && "$work/venv/bin/pip" wheel -q --no-deps -w "$out" "$sdist")
ls "$out"/kinred_rs-*.whl
