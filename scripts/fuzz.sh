#!/usr/bin/env bash
# Fuzz every file reader with libFuzzer (cargo-fuzz, nightly toolchain, AddressSanitizer):
#   scripts/fuzz.sh [SECONDS] [TARGET...]
# SECONDS per target (default 600); TARGETs default to all of: bvh wav transcript glove bundle
# checkpoint npz. Corpora grow in fuzz/corpus/<target> (seeded from the test fixtures and
# fuzz/seeds), crashes land in fuzz/artifacts/<target>. Needs `rustup toolchain install nightly`
# and `cargo install cargo-fuzz`. See docs/fuzzing.md.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-600}
shift || true
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(bvh wav transcript glove bundle checkpoint npz)

seed() {
  local target=$1; shift
  mkdir -p "fuzz/corpus/$target"
  for f in "$@"; do
    [ -f "$f" ] && cp -n "$f" "fuzz/corpus/$target/" 2>/dev/null || true
  done
}
seed bvh assets/trinity_template.bvh crates/eval/tests/fixtures/genea2020-official/inputs/GT/seq1.bvh \
  crates/eval/tests/fixtures/parity/gt/*.bvh tests/fixtures/regressions/bvh/*
seed wav crates/audio/tests/fixtures/english_8k_mono.wav crates/audio/tests/fixtures/silence_44k_stereo.wav \
  tests/fixtures/regressions/wav/*
seed transcript crates/text/tests/fixtures/*transcript*.json tests/fixtures/regressions/transcript/*
seed glove crates/text/tests/fixtures/glove_tiny.txt tests/fixtures/regressions/glove/*
seed bundle fuzz/seeds/bundle/* tests/fixtures/regressions/bundle/*
seed checkpoint crates/model/tests/fixtures/hostile/*.ckpt tests/fixtures/regressions/checkpoint/*
seed npz crates/model/tests/fixtures/parity/seq2seq_audio/mean_pose.npz \
  crates/bvh/tests/fixtures/bvh_mean_pose_savez_layout.npz tests/fixtures/regressions/npz/*

cargo +nightly fuzz build -O "${targets[@]/#/}" >/dev/null 2>&1 || cargo +nightly fuzz build -O
for t in "${targets[@]}"; do
  echo "== $t: ${seconds}s"
  mkdir -p "fuzz/artifacts/$t"
  cargo +nightly fuzz run -O "$t" "fuzz/corpus/$t" -- \
    -max_total_time="$seconds" -rss_limit_mb=2048 -malloc_limit_mb=1024 -timeout=10 \
    -max_len=1048576 -print_final_stats=1 2>&1 | grep -E "^(stat::|==|SUMMARY|Done|#[0-9]+ +DONE)|ERROR|crash-|oom-|timeout-" || true
done
