#!/usr/bin/env bash
# Reproduces models/full.safetensors from nothing: the data, then each stage of the recipe that
# models/README.md ("How to reproduce") describes. Each stage starts from the previous stage's
# 16-bit weights. About 9 hours on a 2-core CPU; `ugrasp train --resume` continues a stopped stage.
# Usage: models/train-full.sh [UGRASP]   (UGRASP: the ugrasp binary; default `cargo run --release -p ugrasp --`)
set -euo pipefail
cd "$(dirname "$0")/.."
UGRASP=${1:-"cargo run --release -p ugrasp --"}
u() { $UGRASP "$@"; }
common=(--data data/synth --variant full --stage main --size 160 --lambda-cos 10 --lambda-sin 10 --lambda-width 10 --max-val 200)

u synth --n 2000 --seed 1 --out data/synth
u synth --n 2000 --seed 3 --out data/extra

# background: the background module alone, on the object masks (mask MSE), at 336².
u train --data data/synth --variant full --stage background --epochs 3 --max-val 100 --out runs/full-bem
# main: the main network at 160², the module loaded and frozen but for its last decoder layer.
u train --data data/synth --variant full --stage main --size 160 --lambda-width 10 --max-val 200 \
    --background runs/full-bem/model.safetensors --epochs 3 --out runs/full-main0
# main, continued: a lower learning rate, the angle and width terms weighted 10 (epoch 5 kept).
u train "${common[@]}" --init runs/full-main0/model.safetensors --lr 3e-4 --epochs 5 --out runs/full-main
u model pack --from runs/full-main/model.safetensors --to runs/full-main/packed.safetensors
# elongation: the angle terms weighted by the object's elongation (epoch 5 kept).
u train "${common[@]}" --init runs/full-main/packed.safetensors --lr 1e-4 --angle-weight elongation --epochs 5 --out runs/full-elong
u model pack --from runs/full-elong/model.safetensors --to runs/full-elong/packed.safetensors
# cosine: lr 1e-4 decayed by half a cosine to 1e-6 over 6 epochs (the run's best epoch kept).
u train "${common[@]}" --init runs/full-elong/packed.safetensors --lr 1e-4 --lr-schedule cosine --lr-min 1e-6 \
    --angle-weight elongation --epochs 6 --out runs/full-cosine
u model pack --from runs/full-cosine/best.safetensors --to runs/full-cosine/packed.safetensors
# no-augment: the same without the loader's rotation and zoom.
u train "${common[@]}" --init runs/full-cosine/packed.safetensors --lr 1e-4 --lr-schedule cosine --lr-min 1e-6 \
    --angle-weight elongation --no-augment --epochs 3 --out runs/full-noaug
u model pack --from runs/full-noaug/model.safetensors --to runs/full-noaug/packed.safetensors
# reach: the labels on what the fingers reach, two runs (the second from the first's epoch 2 of 4).
u train "${common[@]}" --init runs/full-noaug/packed.safetensors --labels reach --lr 1e-4 --lr-schedule cosine \
    --lr-min 1e-6 --angle-weight elongation --no-augment --epochs 4 --out runs/full-reach0
u train "${common[@]}" --init runs/full-reach0/epoch-2.safetensors --labels reach --lr 2e-4 --lr-schedule cosine \
    --lr-min 1e-6 --lambda-q 10 --angle-weight elongation --no-augment --epochs 5 --out runs/full-reach
u model pack --from runs/full-reach/model.safetensors --to runs/full-reach/packed.safetensors
# paper-or-reach: the paper's label where the generator's trial held it, else the reach label where that held.
u train "${common[@]}" --init runs/full-reach/packed.safetensors --labels paper-or-reach --lr 1e-4 --lr-schedule cosine \
    --lr-min 1e-6 --angle-weight elongation --no-augment --epochs 3 --out runs/full-por
u model pack --from runs/full-por/model.safetensors --to runs/full-por/packed.safetensors
# more-scenes: the same labels with 2 000 more scenes of another seed (training only).
u train "${common[@]}" --train-also data/extra --init runs/full-por/packed.safetensors --labels paper-or-reach \
    --lr 5e-5 --lr-schedule cosine --lr-min 1e-6 --angle-weight elongation --no-augment --epochs 2 --out runs/full-more
u model pack --from runs/full-more/model.safetensors --to models/full.safetensors
