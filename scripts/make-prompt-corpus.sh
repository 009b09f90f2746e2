#!/usr/bin/env bash
# Build a corpus of real human speech in the GENEA 2020 layout, from the voice prompts that Debian ships
# for the Asterisk PBX (studio recordings of four professional speakers, 8 kHz 16-bit):
#   OUT_DIR/Audio/Prompts_NNN.wav   prompts of one speaker joined with pauses, 44.1 kHz 16-bit mono, a
#                                   noise floor and a level drawn per recording
#   OUT_DIR/Clean/Prompts_NNN.wav   the same speech without noise or level change (what the motion follows)
#   OUT_DIR/Motion/Prompts_NNN.bvh  `gesturegen synth` motion of the clean speech, Trinity skeleton, 60 fps
#   OUT_DIR/corpus.tsv              name speaker prompts lead_s tail_s noise peak_dbfs seed duration_s
# Speakers (packages, licence): June Wallack, fr-CA (asterisk-core-sounds-fr-wav, CC-BY-SA-3.0); Carlo,
# it-IT (asterisk-core-sounds-it-wav, CC-BY-SA-3.0); IvrvoiceRU, ru-RU (asterisk-core-sounds-ru-wav,
# CC-BY-SA-3.0); Paola Dal Zot for Marco Menardi, it-IT (asterisk-prompt-it-menardi-wav, CC-BY-SA-3.0 IT).
# About 80 minutes of speech in all. Allison Smith's prompts (the en and es packages) are left out: three of
# her English prompts are in the real-speech check set (tests/fixtures/real-speech).
# Only the top-level phrase prompts are used (not digits/, letters/, phonetic/, silence/), without tones.
# Pauses between prompts: 0.15–0.6 s (60 %), 0.6–1.5 s (30 %) or 1.5–3 s (10 %), like the phrase breaks
# and pauses of spontaneous speech; 0.3–2 s of lead and tail. Noise: a white/pink/brown floor at 15–45 dB
# below the speech's RMS; peak level −30 to −3 dBFS. Everything is fixed by --seed (sox runs in
# repeatable mode).
#
# Usage: scripts/make-prompt-corpus.sh OUT_DIR [--minutes M] [--seed S] [--jobs J] [--force]
#   --minutes M   total length to reach, in minutes (default 120; prompts are reused once every prompt of
#                 a speaker has been used, in a new order)
#   --seed S      corpus seed (default 7)
#   --jobs J      recordings built in parallel (default: number of CPUs)
#   --force       replace an existing OUT_DIR/Audio, Clean and Motion
# Needs (Debian bookworm): apt-get install sox asterisk-core-sounds-fr-wav asterisk-core-sounds-it-wav
# asterisk-core-sounds-ru-wav asterisk-prompt-it-menardi-wav, and a Rust toolchain unless GESTUREGEN names
# a gesturegen binary. Train on it together with the demo corpus by linking both into one folder
# (docs/training.md#real-speech-the-prompt-corpus).
set -euo pipefail

usage() { awk 'NR > 1 && !/^#/ { exit } NR > 1 { sub(/^# ?/, ""); print }' "$0"; }

out_dir="" minutes=120 seed=7 force=0
jobs=$(nproc 2>/dev/null || echo 2)
while [[ $# -gt 0 ]]; do
  case "$1" in
    --minutes) minutes="${2:?--minutes needs a value}"; shift 2 ;;
    --seed) seed="${2:?--seed needs a value}"; shift 2 ;;
    --jobs) jobs="${2:?--jobs needs a value}"; shift 2 ;;
    --force) force=1; shift ;;
    -h|--help) usage; exit 0 ;;
    -*) echo "error: unknown option $1" >&2; usage >&2; exit 2 ;;
    *) [[ -z "$out_dir" ]] || { echo "error: one OUT_DIR only" >&2; exit 2; }; out_dir="$1"; shift ;;
  esac
done
[[ -n "$out_dir" ]] || { usage >&2; exit 2; }
[[ "$minutes" =~ ^[0-9]+$ && "$minutes" -gt 0 ]] || { echo "error: --minutes must be a positive integer" >&2; exit 2; }
[[ "$seed" =~ ^[0-9]+$ ]] || { echo "error: --seed must be a non-negative integer" >&2; exit 2; }
command -v sox >/dev/null 2>&1 || { echo "error: sox not found; install with: apt-get install sox" >&2; exit 1; }

# sox's repeatable mode for every call (its dither and noise are seeded the same way each run)
export SOX_OPTS="-R ${SOX_OPTS:-}"
sounds=/usr/share/asterisk/sounds
speakers=(fr_CA_f_June it_IT_m_Carlo it_IT_f_Menardi ru_RU_f_IvrvoiceRU)
packages=(asterisk-core-sounds-fr-wav asterisk-core-sounds-it-wav asterisk-prompt-it-menardi-wav asterisk-core-sounds-ru-wav)
for i in "${!speakers[@]}"; do
  ls "$sounds/${speakers[$i]}"/*.wav >/dev/null 2>&1 || {
    echo "error: $sounds/${speakers[$i]}: no prompts; install with: apt-get install ${packages[$i]}" >&2; exit 1; }
done

if [[ -z "${GESTUREGEN:-}" ]]; then
  root=$(cd "$(dirname "$0")/.." && pwd)
  (cd "$root" && cargo build --release --bin gesturegen --quiet)
  GESTUREGEN="${CARGO_TARGET_DIR:-$root/target}/release/gesturegen"
fi

for sub in Audio Clean Motion; do
  if [[ -d "$out_dir/$sub" && -n "$(ls -A "$out_dir/$sub")" && $force -eq 0 ]]; then
    echo "error: $out_dir/$sub is not empty (pass --force to replace it)" >&2; exit 1
  fi
done
rm -rf "$out_dir/Audio" "$out_dir/Clean" "$out_dir/Motion"
mkdir -p "$out_dir/Audio" "$out_dir/Clean" "$out_dir/Motion"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# Prompt lists and lengths, per speaker: phrase prompts only, no tones or beeps.
for i in "${!speakers[@]}"; do
  for f in "$sounds/${speakers[$i]}"/*.wav; do
    case "$(basename "$f")" in *tone*|*beep*|*silence*) continue ;; esac
    printf '%s\t%s\n' "$f" "$(soxi -D "$f")"
  done | awk -F'\t' '$2 >= 0.4' > "$work/prompts$i.tsv"
done

# The plan: one line per recording, drawn with awk's seeded generator (portable and repeatable).
awk -v seed="$seed" -v total="$(( minutes * 60 ))" -v n="${#speakers[@]}" -v work="$work" '
  function uniform(a, b) { return a + (b - a) * rand() }
  function shuffle(s,   i, j, t) { for (i = count[s]; i > 1; i--) { j = int(rand() * i) + 1; t = order[s, i]; order[s, i] = order[s, j]; order[s, j] = t }; next_of[s] = 1 }
  BEGIN {
    srand(seed)
    for (s = 0; s < n; s++) {
      file = work "/prompts" s ".tsv"
      while ((getline line < file) > 0) { split(line, p, "\t"); count[s]++; path[s, count[s]] = p[1]; len[s, count[s]] = p[2]; order[s, count[s]] = count[s] }
      shuffle(s)
    }
    done = 0; r = 0
    while (done < total) {
      r++; s = (r - 1) % n
      target = uniform(40, 80); lead = uniform(0.3, 2); tail = uniform(0.3, 2); t = lead + tail
      list = ""
      while (t < target) {
        if (next_of[s] > count[s]) shuffle(s)
        k = order[s, next_of[s]++]
        u = rand(); pause = (u < 0.6) ? uniform(0.15, 0.6) : (u < 0.9) ? uniform(0.6, 1.5) : uniform(1.5, 3)
        list = list sprintf(" %s:%.3f", path[s, k], pause); t += len[s, k] + pause
      }
      u = rand(); kind = (u < 1 / 3) ? "whitenoise" : (u < 2 / 3) ? "pinknoise" : "brownnoise"
      printf "Prompts_%03d\t%s\t%.3f\t%.3f\t%s:%.1f\t%.1f\t%d\t%s\n", r, s, lead, tail, kind, uniform(15, 45), uniform(-30, -3), int(rand() * 1000000), substr(list, 2)
      done += t
    }
  }' > "$work/plan.tsv"

build() {   # one plan line
  local name s lead tail noise peak rseed list
  IFS=$'\t' read -r name s lead tail noise peak rseed list <<< "$1"
  local dir="$work/$name"; mkdir -p "$dir"
  local pieces=() i=0 item
  for item in $list; do
    i=$((i + 1))
    # each prompt: its own leading and trailing silence trimmed, then its pause
    sox "${item%:*}" -r 44100 -c 1 -e floating-point -b 32 "$dir/p$i.wav" gain -6 rate 44100 \
      silence 1 0.01 -56d reverse silence 1 0.01 -56d reverse pad 0 "${item##*:}"
    pieces+=("$dir/p$i.wav")
  done
  sox -n -r 44100 -c 1 -e floating-point -b 32 "$dir/lead.wav" trim 0 "$lead"
  sox -n -r 44100 -c 1 -e floating-point -b 32 "$dir/tail.wav" trim 0 "$tail"
  sox "$dir/lead.wav" "${pieces[@]}" "$dir/tail.wav" "$dir/speech.wav" gain -n -12
  sox "$dir/speech.wav" -r 44100 -c 1 -e signed-integer -b 16 "$out_dir/Clean/$name.wav" gain -n -3
  local rms dur
  rms=$(sox "$dir/speech.wav" -n stats 2>&1 | awk '$1 == "RMS" && $2 == "lev" { print $4 }')
  dur=$(soxi -D "$dir/speech.wav")
  local offset nrms
  offset=$(awk -v o="$((rseed % 1000))" 'BEGIN { printf "%.2f", o / 100 }')   # -R seeds every noise alike
  sox -n -r 44100 -c 1 -e floating-point -b 32 "$dir/noise0.wav" synth "$(awk -v d="$dur" -v o="$offset" 'BEGIN { printf "%.6f", d + o }')" "${noise%:*}" trim "$offset" gain -10
  nrms=$(sox "$dir/noise0.wav" -n stats 2>&1 | awk '$1 == "RMS" && $2 == "lev" { print $4 }')
  sox "$dir/noise0.wav" "$dir/noise.wav" gain "$(awk -v r="$rms" -v n="$nrms" -v snr="${noise##*:}" 'BEGIN { printf "%.2f", r - snr - n }')"
  sox -m "$dir/speech.wav" "$dir/noise.wav" "$dir/mix.wav" trim 0 "$dur"
  sox "$dir/mix.wav" -r 44100 -c 1 -e signed-integer -b 16 "$out_dir/Audio/$name.wav" gain -n "$peak"
  "$GESTUREGEN" synth "$out_dir/Clean/$name.wav" -o "$out_dir/Motion/$name.bvh" --seed "$rseed" --force >/dev/null
  printf '%s\t%s\t%d\t%s\t%s\t%s\t%s\t%s\t%s\n' "$name" "${speakers[$s]}" "$i" "$lead" "$tail" "$noise" "$peak" "$rseed" "$dur" > "$dir/row.tsv"
  rm -f "$dir"/*.wav
}
export -f build
export work out_dir GESTUREGEN
export speakers_list="${speakers[*]}"

running=0
while IFS= read -r line; do
  (speakers=($speakers_list); build "$line") &
  running=$((running + 1))
  if [[ $running -ge $jobs ]]; then wait -n; running=$((running - 1)); fi
done < "$work/plan.tsv"
wait

{
  printf 'name\tspeaker\tprompts\tlead_s\ttail_s\tnoise\tpeak_dbfs\tseed\tduration_s\n'
  cut -f1 "$work/plan.tsv" | while read -r name; do cat "$work/$name/row.tsv"; done
} > "$out_dir/corpus.tsv"
awk -F'\t' 'NR > 1 { n++; s += $9 } END { printf "%d recordings, %.1f min of real speech in %s\n", n, s / 60, dir }' dir="$out_dir" "$out_dir/corpus.tsv"
