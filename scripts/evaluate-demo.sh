#!/usr/bin/env bash
# The README's evaluation table: ground truth vs the default model vs the procedural baseline vs a
# mean-pose "system" on held-out recordings of the demo corpus (scripts/make-demo-corpus.sh).
# usage: scripts/evaluate-demo.sh CORPUS_DIR WORK_DIR [RECORDING…]   (default: Recording_001..003, the
# recordings the default model was validated on and never trained on)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
corpus=${1:?usage: evaluate-demo.sh CORPUS_DIR WORK_DIR [RECORDING…]}
work=${2:?usage: evaluate-demo.sh CORPUS_DIR WORK_DIR [RECORDING…]}
shift 2
recordings=("$@")
[ ${#recordings[@]} -gt 0 ] || recordings=(Recording_001 Recording_002 Recording_003)
if [ -z "${GESTUREGEN:-}" ]; then
  (cd "$here/.." && cargo build --release --bin gesturegen)
  GESTUREGEN="$here/../target/release/gesturegen"
fi
g=$GESTUREGEN
mkdir -p "$work"/{gt,model,synth60,synth,mean,feats,meanfeats}
for r in "${recordings[@]}"; do
  # ground truth and the procedural baseline (another seed than the corpus') at the models' 20 fps
  "$g" bvh resave "$corpus/Motion/$r.bvh" --fps 20 -o "$work/gt/$r.bvh"
  "$g" generate "$corpus/Audio/$r.wav" -o "$work/model/$r.bvh"
  "$g" synth "$corpus/Audio/$r.wav" --seed 777 -o "$work/synth60/$r.bvh"
  "$g" bvh resave "$work/synth60/$r.bvh" --fps 20 -o "$work/synth/$r.bvh"
  "$g" motion encode "$work/gt/$r.bvh" -o "$work/feats/$r.npy"
done
"$g" motion mean-pose $(for r in "${recordings[@]}"; do printf "%s " "$work/feats/$r.npy"; done) -o "$work/meanfeats" --force
for r in "${recordings[@]}"; do
  "$g" motion decode "$work/meanfeats/$r.npy" -o "$work/mean/$r.bvh"
done
"$g" evaluate --gt "$work/gt" --pred "$work/model" --pred "$work/synth" --pred "$work/mean" \
  --name default-model --name procedural --name mean-pose --audio "$corpus/Audio" \
  --json "$work/eval.json" --plot "$work/eval.png"
