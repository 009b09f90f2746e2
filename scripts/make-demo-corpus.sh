#!/usr/bin/env bash
# Build the gesturegen demo corpus in the GENEA 2020 layout:
#   OUT_DIR/Audio/Recording_NNN.wav   espeak-ng speech, 44.1 kHz 16-bit mono, with pauses and
#                                     recording-level degradations (gain, noise, reverb, band limits)
#   OUT_DIR/Motion/Recording_NNN.bvh  `gesturegen synth` motion on the Trinity skeleton, 60 fps
#   OUT_DIR/corpus.tsv                what each recording is: voice, rate, pitch, effects, seeds
# Everything is fixed by --seed: the same command gives the same corpus (sox runs in repeatable mode).
#
# Usage: scripts/make-demo-corpus.sh OUT_DIR [--minutes M] [--seed S] [--jobs J] [--force]
#   --minutes M   total audio length to reach, in minutes (default 60); recordings are 40–80 s each
#   --seed S      corpus seed (default 2020)
#   --jobs J      recordings built in parallel (default: number of CPUs)
#   --force       replace an existing non-empty OUT_DIR/Audio or OUT_DIR/Motion
# Needs espeak-ng and sox (Debian/Ubuntu: apt-get install espeak-ng sox) and a Rust toolchain; builds
# the release `gesturegen` binary unless GESTUREGEN names one.
set -euo pipefail

usage() { sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; }

out_dir=""
minutes=60
seed=2020
jobs=$(nproc 2>/dev/null || echo 2)
force=0
while [[ $# -gt 0 ]]; do
  case "$1" in
    --minutes) minutes="${2:?--minutes needs a value}"; shift 2 ;;
    --seed) seed="${2:?--seed needs a value}"; shift 2 ;;
    --jobs) jobs="${2:?--jobs needs a value}"; shift 2 ;;
    --force) force=1; shift ;;
    -h|--help) usage; exit 0 ;;
    -*) echo "error: unknown option $1" >&2; usage >&2; exit 2 ;;
    *) if [[ -n "$out_dir" ]]; then echo "error: more than one OUT_DIR given" >&2; exit 2; fi
       out_dir="$1"; shift ;;
  esac
done
[[ -n "$out_dir" ]] || { echo "error: OUT_DIR is required" >&2; usage >&2; exit 2; }
[[ "$minutes" =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "error: --minutes must be a number, got '$minutes'" >&2; exit 2; }
[[ "$seed" =~ ^[0-9]+$ ]] || { echo "error: --seed must be a non-negative integer, got '$seed'" >&2; exit 2; }
[[ "$jobs" =~ ^[1-9][0-9]*$ ]] || { echo "error: --jobs must be a positive integer, got '$jobs'" >&2; exit 2; }

missing=()
for tool in espeak-ng sox soxi; do command -v "$tool" >/dev/null 2>&1 || missing+=("$tool"); done
if [[ ${#missing[@]} -gt 0 ]]; then
  echo "error: missing ${missing[*]}; install with: apt-get install espeak-ng sox" >&2
  exit 1
fi

repo="$(cd "$(dirname "$0")/.." && pwd)"
sentences_file="$repo/scripts/demo-sentences.txt"
mapfile -t sentences < <(grep -v '^#' "$sentences_file" | grep -v '^[[:space:]]*$')
[[ ${#sentences[@]} -gt 0 ]] || { echo "error: $sentences_file: no sentences" >&2; exit 1; }

if [[ -z "${GESTUREGEN:-}" ]]; then
  command -v cargo >/dev/null 2>&1 || {
    echo "error: cargo not found: install Rust (rustup.rs) or set GESTUREGEN to a gesturegen binary" >&2
    exit 1
  }
  echo "building the release gesturegen binary…" >&2
  (cd "$repo" && cargo build --release --quiet --bin gesturegen)
  GESTUREGEN="$repo/target/release/gesturegen"
fi
[[ -x "$GESTUREGEN" ]] || { echo "error: $GESTUREGEN is not an executable" >&2; exit 1; }

mkdir -p "$out_dir/Audio" "$out_dir/Motion"
for sub in Audio Motion; do
  if [[ $force -eq 0 && -n "$(ls -A "$out_dir/$sub")" ]]; then
    echo "error: $out_dir/$sub is not empty (pass --force to replace its contents)" >&2
    exit 1
  fi
done
rm -f "$out_dir"/Audio/*.wav "$out_dir"/Motion/*.bvh "$out_dir/corpus.tsv"

# sox -R: repeatable mode, so noise and dither are seeded and the corpus is byte-identical on every run;
# -D: no dither (it only adds LSB noise, and clipped at the -1 dBFS peaks).
export SOX_OPTS="-R -D"

# A 31-bit LCG (glibc constants) in plain shell arithmetic: deterministic on every machine, unlike awk's
# rand(). `next` leaves 23 random bits in R.
rng=0
next() { rng=$(( (rng * 1103515245 + 12345) % 2147483648 )); R=$(( rng >> 8 )); }
pick() { next; R=$(( R % $1 )); }                             # R := uniform integer in [0, $1)
uniform() { next; F=$(awk -v r="$R" -v lo="$1" -v hi="$2" 'BEGIN { printf "%.3f", lo + (hi - lo) * r / 8388608 }'); }

voices=(en en-us en-gb en-gb-scotland en-gb-x-rp en-gb-x-gbclan en-gb-x-gbcwmd en-029 en-us-nyc)
variants=(m1 m2 m3 m4 m5 m6 m7 f1 f2 f3 f4 f5 klatt klatt2 klatt3)

# Plan every recording first (cheap, sequential, so the seed fixes everything), then render in parallel.
plan="$out_dir/.plan.tsv"
: > "$plan"
rng=$seed
total=0
target=$(awk -v m="$minutes" 'BEGIN { printf "%d", m * 60 }')
index=0
while [[ $total -lt $target ]]; do
  index=$(( index + 1 ))
  name=$(printf 'Recording_%03d' "$index")
  pick ${#voices[@]}; voice=${voices[$R]}
  pick ${#variants[@]}; voice="$voice+${variants[$R]}"
  pick 70; rate=$(( 130 + R ))                                # words per minute
  pick 60; pitch=$(( 20 + R ))                                # espeak-ng pitch 0–99
  pick 41; length=$(( 40 + R ))                               # seconds of speech and pauses to aim for
  pick ${#sentences[@]}; first=$R                             # read consecutive sentences from here
  uniform 0.3 4.0; lead=$F                                    # silence before the first word
  uniform 0.3 4.0; tail=$F
  uniform -14 -1; gain=$F                                     # peak level, dBFS
  effects=()
  pick 100
  if [[ $R -lt 30 ]]; then                                    # a room: reverberance %, damping %, room scale %
    uniform 10 60; reverberance=$F; pick 70; effects+=(reverb "$reverberance" 50 $(( 30 + R )))
  fi
  pick 100
  if [[ $R -lt 15 ]]; then effects+=(rate 8000 sinc 300-3400)          # telephone
  elif [[ $R -lt 30 ]]; then effects+=(rate 16000)                     # wide-band VoIP / ASR rate
  fi
  noise=none
  pick 100
  if [[ $R -lt 40 ]]; then
    kinds=(whitenoise pinknoise brownnoise); pick 3; kind=${kinds[$R]}
    uniform 15 40; noise="$kind:$F"                           # noise type and SNR below the peak, dB
  fi
  pick 1000000; motion_seed=$R
  printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$name" "$voice" "$rate" "$pitch" "$length" \
    "$first" "$lead" "$tail" "$gain" "${effects[*]:-none}" "$noise" "$motion_seed" >> "$plan"
  total=$(( total + length ))
done

# Render one planned recording, in a forked subshell (which inherits the functions and the sentence
# array); its sentence-level randomness comes from its own seed, so parallel order does not matter.
render() {
  local name="$1" voice="$2" rate="$3" pitch="$4" length="$5" first="$6" lead="$7" tail="$8" gain="$9"
  local effects="${10}" noise="${11}" motion_seed="${12}"
  local work; work=$(mktemp -d)
  rng=$motion_seed
  local parts=() i=$first spoken=0 k=0
  sox -n -r 44100 -c 1 -b 16 "$work/lead.wav" trim 0 "$lead"
  parts+=("$work/lead.wav")
  while awk -v s="$spoken" -v l="$length" 'BEGIN { exit !(s < l) }'; do
    local text="${sentences[$(( i % ${#sentences[@]} ))]}"
    pick 31; local r=$(( rate * (85 + R) / 100 ))             # ±15 % per sentence
    pick 21; local p=$(( pitch - 10 + R )); (( p < 0 )) && p=0
    pick 4; local gap=$R                                      # extra pause between words, 10 ms units
    espeak-ng -v "$voice" -s "$r" -p "$p" -g "$gap" -w "$work/raw.wav" "$text"
    pick 100
    local pause
    if [[ $R -lt 65 ]]; then uniform 0.1 0.6                  # between sentences of one thought
    elif [[ $R -lt 92 ]]; then uniform 0.6 1.8                # a breath, a new point
    else uniform 2.0 5.0                                      # thinking, or a long silence
    fi
    pause=$F
    sox "$work/raw.wav" -r 44100 -b 16 "$work/s$k.wav" gain -3 pad 0 "$pause"    # headroom for resampling
    parts+=("$work/s$k.wav")
    spoken=$(awk -v s="$spoken" -v d="$(soxi -D "$work/s$k.wav")" 'BEGIN { print s + d }')
    i=$(( i + 1 )); k=$(( k + 1 ))
  done
  sox -n -r 44100 -c 1 -b 16 "$work/tail.wav" trim 0 "$tail"
  parts+=("$work/tail.wav")
  sox "${parts[@]}" "$work/speech.wav"
  local fx=()
  [[ "$effects" != none ]] && read -r -a fx <<< "$effects"
  # Headroom first so that reverb cannot clip; the final level is set by the last gain -n.
  sox "$work/speech.wav" -r 44100 -b 16 "$work/shaped.wav" gain -n -6 "${fx[@]}" rate 44100 gain -n "$gain"
  if [[ "$noise" != none ]]; then
    local kind="${noise%%:*}" snr="${noise#*:}"
    local dur; dur=$(soxi -D "$work/shaped.wav")
    local level; level=$(awk -v g="$gain" -v s="$snr" 'BEGIN { printf "%.2f", g - s }')
    sox -n -r 44100 -c 1 -b 16 "$work/noise.wav" synth "$dur" "$kind" gain -n "$level"
    sox -m -v 1 "$work/shaped.wav" -v 1 "$work/noise.wav" -b 16 "$work/final.wav"
  else
    mv "$work/shaped.wav" "$work/final.wav"
  fi
  mv "$work/final.wav" "$out_dir/Audio/$name.wav"
  "$GESTUREGEN" synth "$out_dir/Audio/$name.wav" -o "$out_dir/Motion/$name.bvh" --seed "$motion_seed" --force
  rm -rf "$work"
  echo "$name done" >&2
}
# Run up to $jobs renders at once.
running=0
failed=0
while IFS=$'\t' read -r -a row; do
  ( render "${row[@]}" ) &
  running=$(( running + 1 ))
  if [[ $running -ge $jobs ]]; then
    wait -n || failed=1
    running=$(( running - 1 ))
  fi
done < "$plan"
while [[ $running -gt 0 ]]; do wait -n || failed=1; running=$(( running - 1 )); done
[[ $failed -eq 0 ]] || { echo "error: some recordings failed (see above)" >&2; exit 1; }

{
  printf 'name\tvoice\trate_wpm\tpitch\ttarget_s\tfirst_sentence\tlead_s\ttail_s\tpeak_dbfs\teffects\tnoise_type:snr_db\tseed\tduration_s\n'
  while IFS=$'\t' read -r -a row; do
    printf '%s\t' "${row[@]}"
    soxi -D "$out_dir/Audio/${row[0]}.wav"
  done < "$plan"
} > "$out_dir/corpus.tsv"
rm -f "$plan"
awk -F'\t' 'NR > 1 { s += $13; n++ } END { printf "%d recordings, %.1f minutes of audio\n", n, s / 60 }' "$out_dir/corpus.tsv"
