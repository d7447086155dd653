#!/usr/bin/env bash
# Makes docs/results.md: every table in it, each section headed by the command, the machine and
# the time that made it (`ugrasp eval … --report docs/results.md`). About 70 minutes on 2 cores.
# Usage: docs/results.sh [UGRASP]   (default: target/release/ugrasp, built if missing)
set -euo pipefail
cd "$(dirname "$0")/.."
UGRASP=${1:-target/release/ugrasp}
[ -x "$UGRASP" ] || cargo build --release -p ugrasp
out=docs/results.md
models=models/full.safetensors,models/baseline.safetensors,models/confidence.safetensors,models/background.safetensors,models/depth-only.safetensors
cat > "$out" <<'HEAD'
# Results

The current figures of the shipped models (`models/README.md`), made by `docs/results.sh`: each
section is one `ugrasp eval` run, headed by its command, the machine and the minutes it took.
Every scene here comes from the project's own renderer and depth model, and "held" is the
world's own: rapier3d's contact mechanics after the lift and a shake (every closed-loop
section), or its geometric judge (contacts in a friction cone: the dataset trials; each closed-loop
trial's CSV row gives the judge's verdict beside the engine's). The figures compare models with each other on this world,
not with the paper's real arm. The randomized world's sections (its training ranges, every
range, and three worlds that each leave one factor out of the full model's training) are other
looks of the same renderer; the baseline and depth-only rows there are networks trained on the
fixed world alone. The families sections are object families no shipped model trained on (convex
shapes, two-part tools, mugs and bowls, the shipped mesh files). On an independent renderer's scenes the full network, before its randomized
stage, scored 47.5 % by rectangles (`models/README.md`, "Limitations"). Under
simulated time the trials repeat for a seed whatever the machine's load; PT (perception's
wall-clock time per frame) does not, and grows on a machine doing other work.
HEAD
[ -f data/synth/dataset.json ] || "$UGRASP" synth --n 2000 --seed 1 --out data/synth
[ -f data/heldout/dataset.json ] || "$UGRASP" synth --n 40 --seed 77 --out data/heldout
"$UGRASP" eval --data data/synth --samples val --model "$models" --report "$out" \
    --title "The dataset metric on the validation split (400 samples)"
"$UGRASP" eval --data data/heldout --samples all --model "$models" --report "$out" \
    --title "The dataset metric on 40 scenes of another seed"
"$UGRASP" eval --model models/full.safetensors,oracle,oracle-reach --sets adversarial,household,bottles \
    --trials 20 --orientation viewpoint,surface-normal --generations 50 --out runs/eval-table2 --report "$out" \
    --title "Closed loop with physics: the full model against the oracles, both pose options (Table II), 20 trials per set"
"$UGRASP" eval --model models/full.safetensors,oracle,oracle-reach --sets bottles-22.5,bottles-45 \
    --trials 20 --orientation viewpoint,surface-normal --generations 50 --out runs/eval-pitched --report "$out" \
    --title "Closed loop with physics: the bottles seen pitched 22.5° and 45°, both pose options, 20 trials per set"
"$UGRASP" eval --model "$models" --sets adversarial,household,bottles --trials 20 --orientation viewpoint \
    --generations 50 --out runs/eval-table1 --report "$out" \
    --title "Closed loop with physics: the ablation (Table I), 20 trials per set"
"$UGRASP" eval --model "$models" --sets adversarial,household,bottles --trials 20 --orientation surface-normal \
    --generations 50 --out runs/eval-table1-normals --report "$out" \
    --title "Closed loop with physics: the ablation (Table I) with the surface-normal pose option, 20 trials per set"
"$UGRASP" agreement --samples 150 --report "$out"
# The randomized world (`models/train-randomized.sh` makes data/rand-train; the full model is
# trained on its world, the other models on the fixed world only).
randomized=models/full.safetensors,models/baseline.safetensors,models/depth-only.safetensors
[ -f data/rand-train/dataset.json ] || "$UGRASP" synth --n 2500 --seed 21 --world config/world/train.toml --out data/rand-train
[ -f data/randomized/dataset.json ] || "$UGRASP" synth --n 300 --seed 41 --world config/world/randomized.toml --out data/randomized
[ -f data/held-out-depth/dataset.json ] || "$UGRASP" synth --n 200 --seed 31 --world config/world/held-out-depth.toml --out data/held-out-depth
[ -f data/held-out-view/dataset.json ] || "$UGRASP" synth --n 200 --seed 32 --world config/world/held-out-view.toml --side-share 0 --out data/held-out-view
[ -f data/held-out-table/dataset.json ] || "$UGRASP" synth --n 200 --seed 33 --world config/world/held-out-table.toml --out data/held-out-table
"$UGRASP" eval --data data/rand-train --samples val --model "$randomized" --report "$out" \
    --title "The randomized world: the training world's held-back split (500 samples)"
"$UGRASP" eval --data data/randomized --samples all --model "$randomized" --report "$out" \
    --title "The randomized world: every range, 300 scenes of another seed"
"$UGRASP" eval --data data/held-out-depth --samples all --model "$randomized" --report "$out" \
    --title "Left out of training: the stereo depth model (200 scenes)"
"$UGRASP" eval --data data/held-out-view --samples all --model "$randomized" --report "$out" \
    --title "Left out of training: pitches of 30–45° from 0.55–0.65 m (200 scenes)"
"$UGRASP" eval --data data/held-out-table --samples all --model "$randomized" --report "$out" \
    --title "Left out of training: wood and speckled tables (200 scenes)"
# Families no model trained on, in the training world (`models/train-randomized.sh` makes
# the sets): procedural convex shapes, T/L tools, mugs and bowls, and the shipped mesh files.
for family in shapes tools hollow; do
    [ -f "data/family-$family/dataset.json" ] || "$UGRASP" synth --n 200 --seed 61 --families "$family" --world config/world/train.toml --out "data/family-$family"
done
[ -f data/family-meshes/dataset.json ] || "$UGRASP" synth --n 200 --seed 61 --families meshes --world config/world/meshes.toml --out data/family-meshes
"$UGRASP" eval --data data/family-shapes --samples all --model "$randomized" --report "$out" \
    --title "Families beyond the paper's: hulls, superquadrics, capsules, extrusions (200 scenes)"
"$UGRASP" eval --data data/family-tools --samples all --model "$randomized" --report "$out" \
    --title "Families beyond the paper's: T- and L-shaped tools (200 scenes)"
"$UGRASP" eval --data data/family-hollow --samples all --model "$randomized" --report "$out" \
    --title "Families beyond the paper's: mugs and bowls (200 scenes)"
"$UGRASP" eval --data data/family-meshes --samples all --model "$randomized" --report "$out" \
    --title "Families beyond the paper's: the shipped mesh files (200 scenes, every range)"
"$UGRASP" eval --model models/full.safetensors,oracle --sets shapes,tools,hollow --trials 20 --orientation viewpoint \
    --generations 10 --out runs/eval-families --report "$out" \
    --title "Closed loop with physics: families beyond the paper's, full and oracle, 20 trials per set"
