#!/usr/bin/env bash
# Installs the built wheel into a fresh virtual environment, away from the source tree, and
# checks that it works there: import, the kinred command, and a short `kinred reproduce`.
set -euo pipefail
python=${1:-python3}
dist=$(cd "${2:-dist}" && pwd)
wheel=$(ls "$dist"/kinred_rs-*.whl | head -1)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
echo "== checking $wheel in $work"
"$python" -m venv "$work/venv"
"$work/venv/bin/pip" install -q "$wheel[plot]"
cd "$work"
"$work/venv/bin/python" -c "
import kinred_rs as kr, numpy as np
assert 'site-packages' in kr.__file__, kr.__file__
rec = kr.read_lever_log('foam')
flags, _ = kr.deadband_codec(rec.force, 0.1)
assert round(kr.transmission_rate(flags), 3) == 0.150
print('import ok:', kr.__file__)
"
"$work/venv/bin/kinred" --version
"$work/venv/bin/kinred" simulate --material foam --motion tap --seconds 2 -o "$work/f.txt"
"$work/venv/bin/kinred" evaluate "$work/f.txt" --json
"$work/venv/bin/kinred" reproduce --out "$work/report" --seconds 5 --quiet
test -s "$work/report/report.md"
ls "$work/report/figures" | wc -l
echo "== wheel OK: $(basename "$wheel")"
