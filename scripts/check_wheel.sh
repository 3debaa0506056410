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
# runs a command that must fail with exit 2 and a one-line message mentioning $1
one_line_error() {
    local want=$1 msg rc
    shift
    set +e
    msg=$("$@" 2>&1)
    rc=$?
    set -e
    echo "$msg"
    test "$rc" = 2 && test "$(echo "$msg" | wc -l)" = 1 && echo "$msg" | grep -q "$want"
}
"$work/venv/bin/kinred" --version
# python -m kinred_rs is the kinred command; the licence ships in the wheel
test "$("$work/venv/bin/python" -m kinred_rs --version)" = "$("$work/venv/bin/kinred" --version)"
ls "$work"/venv/lib/python*/site-packages/kinred_rs-*.dist-info/licenses/LICENSE >/dev/null
"$work/venv/bin/kinred" simulate --material foam --motion tap --seconds 2 -o "$work/f.txt"
"$work/venv/bin/kinred" evaluate "$work/f.txt" --json
# the shipped LSTM models are in the wheel
"$work/venv/bin/kinred" evaluate "$work/f.txt" --codec lstm --signal force --json
# without the train extra, kinred train says so in one line and exits with 2
one_line_error "torch" "$work/venv/bin/kinred" train lstm --signal force --alpha 0.1 -o "$work/m.json"
# without the cluster extra (scikit-learn, scipy), the clustering codecs say so in one line
one_line_error "scikit-learn" "$work/venv/bin/kinred" evaluate "$work/f.txt" --codec kmeans
# without the extras, kinred reproduce refuses in one line, naming the first section it cannot compute
one_line_error "the predictive section cannot be computed.*--skip predictive" \
    "$work/venv/bin/kinred" reproduce --out "$work/refused" --seconds 5 --quiet
test ! -e "$work/refused"
# ... and with those sections skipped it writes the report, saying what it left out
"$work/venv/bin/kinred" reproduce --out "$work/report" --seconds 5 --quiet --skip predictive,cluster,drt,loop,generalisation
test -s "$work/report/report.md"
for s in predictive cluster drt loop generalisation; do grep -q "Skipped.*--skip $s" "$work/report/report.md"; done
# the UMAP codec without the drt extra: one line, exit 2
one_line_error "umap-learn" "$work/venv/bin/kinred" evaluate "$work/f.txt" --codec umap
# PCA without scikit-learn: one line, exit 2; the shipped autoencoder needs nothing more
one_line_error "scikit-learn" "$work/venv/bin/kinred" evaluate "$work/f.txt" --codec pca
"$work/venv/bin/kinred" evaluate "$work/f.txt" --codec sae --json
# the UDP ends: a teleoperator with no operator says so in one line on stderr (stdout has the address)
one_line_error "no packet from an operator" sh -c "'$work/venv/bin/kinred' serve-top --port 0 --wait 0.3 >/dev/null"
ls "$work/report/figures" | wc -l
echo "== wheel OK: $(basename "$wheel")"
