#!/bin/sh
# Trains the shipped models (src/multiarm_sca/models/) on the datasets of
# tools/shipped_models_data.sh and evaluates each on its held-out test sets
# (reports/shipped/NAME.json). Waits for each training set to be complete, so it can run while
# the data are still being generated.
set -e
MSCA=${MSCA:-multiarm-sca}
PY=${PY:-python}
BUDGET=${BUDGET:-1000}
mkdir -p reports/shipped
complete() {
    $PY -c "from multiarm_sca.sampling import open_dataset; open_dataset('$1')" 2>/dev/null
}
ship() {  # model-name dataset-tag seed [pair]
    train="datasets/ship-$2-train.zarr"
    until complete "$train"; do sleep 20; done
    pair=""; [ -n "$4" ] && pair="--pair $4"
    [ -f "src/multiarm_sca/models/$1.npz" ] || $MSCA train --dataset "$train" --budget "$BUDGET" \
        --seed "$3" --jobs 2 --out "src/multiarm_sca/models/$1.npz" -q $pair
    for kind in uniform balanced; do
        until complete "datasets/ship-$2-test-$kind.zarr"; do sleep 20; done
    done
    $MSCA evaluate --model "src/multiarm_sca/models/$1.npz" \
        --dataset "datasets/ship-$2-test-uniform.zarr" \
        --dataset "datasets/ship-$2-test-balanced.zarr" --json "reports/shipped/$1.json"
}
ship panda-pair panda-pair 11
BUDGET=2000  # baxter: at 1000 basis vectors 10 % false alarms after calibration
ship baxter baxter 12
BUDGET=1000
ship panda-trio-a-b panda-trio-a-b 13 a,b
ship panda-trio-a-c panda-trio-a-c 14 a,c
ship panda-trio-b-c panda-trio-b-c 15 b,c
