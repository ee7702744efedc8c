#!/bin/sh
# Generates the datasets the shipped models are trained and evaluated on (datasets/ship-*).
# Usage: sh tools/shipped_models_data.sh   (from the checkout, with the [all] install)
set -e
MSCA=${MSCA:-multiarm-sca}
gen() {  # name scene sampler n seed [pair]
    out="datasets/ship-$1.zarr"
    resume=""; [ -d "$out" ] && resume="--resume"
    pair=""; [ -n "$6" ] && pair="--pair $6"
    $MSCA dataset generate --scene "$2" --sampler "$3" --n "$4" --seed "$5" --features \
        --out "$out" --quiet $pair $resume
}
gen panda-pair-train panda-pair balanced 300000 11
gen panda-pair-test-uniform panda-pair uniform 100000 111
gen panda-pair-test-balanced panda-pair balanced 40000 112
gen baxter-train baxter balanced 300000 12
gen baxter-test-uniform baxter uniform 100000 121
gen baxter-test-balanced baxter balanced 40000 122
for p in a,b a,c b,c; do
    tag=$(echo $p | tr , -)
    s=$(case $p in a,b) echo 13;; a,c) echo 14;; b,c) echo 15;; esac)
    gen panda-trio-$tag-train panda-trio balanced 150000 $s $p
    gen panda-trio-$tag-test-uniform panda-trio uniform 100000 ${s}1 $p
    gen panda-trio-$tag-test-balanced panda-trio balanced 40000 ${s}2 $p
done
