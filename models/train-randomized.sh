#!/usr/bin/env bash
# The full model's last stage: fine-tuned from `models/train-full.sh`'s result on the randomized world's training ranges (`config/world/train.toml`),
# with some of the fixed world's scenes beside them, and the sets that validate it: the
# training world's own held-back split, and three worlds that each leave one factor out of
# training (`config/world/held-out-*.toml`). Run from the repository root; `--resume` in the
# train line continues an interrupted run exactly.
set -euo pipefail
u() { cargo run --release --locked -q -p ugrasp -- "$@"; }

u synth --n 2500 --seed 21 --world config/world/train.toml --out data/rand-train
u synth --n 600 --seed 3 --out data/extra-small
u train --data data/rand-train --train-also data/extra-small --variant full --stage main --size 160 \
    --lambda-cos 10 --lambda-sin 10 --lambda-width 10 --max-val 200 --init models/full.safetensors \
    --labels paper-or-reach --lr 1e-4 --lr-schedule cosine --lr-min 1e-6 --angle-weight elongation \
    --no-augment --epochs 3 --out runs/full-randomized
u model pack --from runs/full-randomized/model.safetensors --to models/full.safetensors

# Validation: the training world's split (`--samples val`), every range, and the held-out worlds
# (`--samples all`); `docs/results.sh` scores them.
u synth --n 300 --seed 41 --world config/world/randomized.toml --out data/randomized
u synth --n 200 --seed 31 --world config/world/held-out-depth.toml --out data/held-out-depth
u synth --n 200 --seed 32 --world config/world/held-out-view.toml --side-share 0 --out data/held-out-view
u synth --n 200 --seed 33 --world config/world/held-out-table.toml --out data/held-out-table
# Families no model trained on, in the training world: convex shapes, tools, hollow shapes, and the
# shipped mesh files (every range).
for family in shapes tools hollow; do
    u synth --n 200 --seed 61 --families "$family" --world config/world/train.toml --out "data/family-$family"
done
u synth --n 200 --seed 61 --families meshes --world config/world/meshes.toml --out data/family-meshes
