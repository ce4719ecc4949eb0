#!/usr/bin/env bash
# The controlled ablations of docs/RESULTS.md: one change from the shipped paper recipe per
# run, a fixed budget of 1,875 optimizer steps (3 epochs of 20,000 demos at batch 32; the
# data-size rows keep the step count), training seed 0, then 200 evaluation episodes per
# condition and 100 uncertainty scenes. ≈ 7–15 min per run on 2 cores.
#
#   bash scripts/ablations.sh            # all rows, skipping finished ones
#   bash scripts/ablations.sh px128 k10  # only these rows
#
# Outputs: runs/abl-<name>/ (run dirs), docs/results/ablations/<name>.json (eval reports);
# `python3 scripts/ablation_table.py docs/results/ablations/*.json` prints the table.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p xtask
X=target/release/xtask

gen() { [ -f "$1/manifest.json" ] || $X gen-data --preset paper --quiet --out "$@"; }
gen data/paper
gen data/paper-px64 --image-size 64
gen data/paper-px128 --image-size 128
gen data/paper-2500 --episodes 4500 --validation 2000
gen data/paper-5000 --episodes 7000 --validation 2000
gen data/paper-10000 --episodes 12000 --validation 2000

mkdir -p docs/results/ablations
run() { # name data epochs [--set overrides...]
    local name=$1 data=$2 ep=$3
    shift 3
    if [ "${#ONLY[@]}" -gt 0 ] && [[ ! " ${ONLY[*]} " =~ " $name " ]]; then return; fi
    # The ablation base is the recipe without e_s/e dropout and without outlier exposure
    # (paper.toml before either was shipped); a row's own overrides come after and win.
    local sets=(--set model.sentence_dropout=0.0 --set model.embedding_dropout=0.0
        --set train.invalid_per_batch=0)
    for s in "$@"; do sets+=(--set "$s"); done
    if [ ! -f "runs/abl-$name/done" ]; then
        rm -rf "runs/abl-$name"
        $X train --preset paper --data "$data" --out "runs/abl-$name" --epochs "$ep" --quiet "${sets[@]}"
        touch "runs/abl-$name/done"
    fi
    $X eval --checkpoint "runs/abl-$name/best" --episodes 200 --uncertainty-scenes 100 \
        --json "docs/results/ablations/$name.json" --quiet
}
ONLY=("$@")
run base data/paper 3
run sdrop data/paper 3 model.sentence_dropout=0.1 model.embedding_dropout=0.1
run oe data/paper 3 model.sentence_dropout=0.1 model.embedding_dropout=0.1 train.invalid_per_batch=8 train.invalid_margin=0.5
run sdrop3 data/paper 3 model.sentence_dropout=0.3 model.embedding_dropout=0.1
run px64 data/paper-px64 3 model.vision.image_height=64 model.vision.image_width=64
run px128 data/paper-px128 3 model.vision.image_height=128 model.vision.image_width=128
run nosent data/paper 3 model.vision.sentence_channel=false
run k10 data/paper 3 model.dmp.basis=10
run k50 data/paper 3 model.dmp.basis=50
run n2500 data/paper-2500 24
run n5000 data/paper-5000 12
run n10000 data/paper-10000 6
