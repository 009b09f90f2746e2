#!/usr/bin/env bash
# Build the gesturegen demo corpus in the GENEA 2020 layout:
#   OUT_DIR/Audio/Recording_NNN.wav   speech read by many free TTS voices (espeak-ng, flite, festival, SVOX
#                                     pico), 44.1 kHz 16-bit mono, with real pauses and recording conditions
#                                     (room reverb, noise, babble, hum, telephone/16 kHz band, level, clipping)
#   OUT_DIR/Clean/Recording_NNN.wav   the same speech before any room, noise, band limit or level change:
#                                     what the motion is made from, so that it follows the speaker alone
#   OUT_DIR/Motion/Recording_NNN.bvh  `gesturegen synth` motion of the clean speech, Trinity skeleton, 60 fps
#   OUT_DIR/corpus.tsv                what each recording is: engine, voice, rate, pitch, conditions, seed
# Everything is fixed by --seed: the same command gives a byte-identical corpus (sox runs in repeatable mode,
# every TTS engine used is deterministic).
#
# Usage: scripts/make-demo-corpus.sh OUT_DIR [--minutes M] [--seed S] [--jobs J] [--force]
#                                            [--no-motion] [--allow-missing-voices]
#        scripts/make-demo-corpus.sh OUT_DIR --motion-only [--jobs J]
#   --minutes M       total audio length to reach, in minutes (default 60); recordings are 40–80 s each
#   --seed S          corpus seed (default 2020)
#   --jobs J          recordings built in parallel (default: number of CPUs)
#   --force           replace an existing non-empty OUT_DIR/Audio or OUT_DIR/Motion
#   --no-motion       render the audio and corpus.tsv only (no gesturegen needed)
#   --motion-only     re-run only `gesturegen synth` for every recording of an existing OUT_DIR/corpus.tsv,
#                     with its seeds, replacing OUT_DIR/Motion/*.bvh (the audio is left as it is)
#   --allow-missing-voices  skip, with a warning, the TTS voices that are not installed (default: stop)
# Voices (each recording one voice; a shuffled deck of 16 gives espeak-ng 6/16 = 37.5 %, every other voice
# 1/16): espeak-ng (8 English accents × 46 variants), flite kal, kal16, awb, rms, slt, festival kal_diphone,
# ked_diphone, cmu_us_slt_arctic_hts, pico2wave en-US, en-GB. Rate ×0.75–1.25 of the engine's normal per
# recording and ±12 % per sentence; pitch per recording and per sentence where the engine has it (not flite
# rms or festival's HTS voice). No MBROLA or OALD-lexicon voices (their licences forbid commercial use).
# Conditions drawn per recording: sox reverb (40 %); white/pink/brown noise at 5–30 dB SNR (50 %) and/or
# babble of 2–5 other voices 5–20 dB below the speech (20 %; 60 % get some noise), SNRs against the RMS of
# the speech before the band limit (the others: a white/pink noise floor at 35–65 dB SNR, lower for quiet
# recordings, so that none has digital silence); 50/60 Hz hum at 15–35 dB SNR (10 %); telephone band,
# 8 kHz 300–3400 Hz (15 %) or 16 kHz (15 %); 1–6 dB of clipping (10 %); peak level −30 to −1 dBFS. Noise,
# babble and reverb tails fill the pauses (0.1–0.6 s, 0.6–1.8 s or 2–5 s after each sentence; 0.3–4 s of
# lead and tail).
# corpus.tsv columns: name engine voice rate (speed factor, 1 = the engine's normal) pitch (espeak-ng
# p0–99 "pNN", flite/festival mean F0 "NNNHz", pico "NNN%", or -) target_s first_sentence lead_s tail_s
# peak_dbfs reverb (sox reverb arguments or none) band (full, telephone, 16khz) noise (kind:snr_db joined
# by +; hum50/hum60 is mains hum) babble (voices:level_db or none) clipping (dB or none) seed duration_s.
# Needs (Debian bookworm): apt-get install sox espeak-ng flite festival festvox-kallpc16k festvox-kdlpc16k
# festvox-us-slt-hts libttspico-utils (libttspico-utils is in the non-free section), and a Rust toolchain
# unless GESTUREGEN names a gesturegen binary (the release binary is built when motion is made).
set -euo pipefail

usage() { awk 'NR > 1 && !/^#/ { exit } NR > 1 { sub(/^# ?/, ""); print }' "$0"; }

out_dir=""
minutes=""
seed=""
jobs=$(nproc 2>/dev/null || echo 2)
force=0
motion=1
motion_only=0
allow_missing=0
while [[ $# -gt 0 ]]; do
  case "$1" in
    --minutes) minutes="${2:?--minutes needs a value}"; shift 2 ;;
    --seed) seed="${2:?--seed needs a value}"; shift 2 ;;
    --jobs) jobs="${2:?--jobs needs a value}"; shift 2 ;;
    --force) force=1; shift ;;
    --no-motion) motion=0; shift ;;
    --motion-only) motion_only=1; shift ;;
    --allow-missing-voices) allow_missing=1; shift ;;
    -h|--help) usage; exit 0 ;;
    -*) echo "error: unknown option $1" >&2; usage >&2; exit 2 ;;
    *) if [[ -n "$out_dir" ]]; then echo "error: more than one OUT_DIR given" >&2; exit 2; fi
       out_dir="$1"; shift ;;
  esac
done
[[ -n "$out_dir" ]] || { echo "error: OUT_DIR is required" >&2; usage >&2; exit 2; }
[[ "$jobs" =~ ^[1-9][0-9]*$ ]] || { echo "error: --jobs must be a positive integer, got '$jobs'" >&2; exit 2; }
if [[ $motion_only -eq 1 ]]; then
  [[ $motion -eq 1 ]] || { echo "error: --motion-only and --no-motion exclude each other" >&2; exit 2; }
  [[ -z "$minutes$seed" ]] || {
    echo "error: --motion-only takes the recordings and seeds from OUT_DIR/corpus.tsv; drop --minutes/--seed" >&2
    exit 2
  }
fi
minutes=${minutes:-60}
seed=${seed:-2020}
[[ "$minutes" =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "error: --minutes must be a number, got '$minutes'" >&2; exit 2; }
[[ "$seed" =~ ^[0-9]+$ ]] || { echo "error: --seed must be a non-negative integer, got '$seed'" >&2; exit 2; }

repo="$(cd "$(dirname "$0")/.." && pwd)"

# sox -R: repeatable mode, so noise is seeded and the corpus is byte-identical on every run; -D: no dither
# (it only adds LSB noise); -V1: errors only (no "clipped N samples" warnings: the clipping is on purpose).
export SOX_OPTS="-R -D -V1"
# Numbers are written with a decimal point whatever the user's locale (awk's printf follows LC_NUMERIC).
if [[ -n "${LC_ALL:-}" ]]; then export LANG="$LC_ALL"; unset LC_ALL; fi
export LC_NUMERIC=C

gesturegen_binary() {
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
}

# Run `$1 FIELDS…` for every tab-separated row of file $2, up to $jobs at once, each in a forked subshell.
for_rows() {
  local fn="$1" rows="$2" running=0 failed=0 row
  while IFS=$'\t' read -r -a row; do
    ( "$fn" "${row[@]}" ) &
    running=$(( running + 1 ))
    if [[ $running -ge $jobs ]]; then
      wait -n || failed=1
      running=$(( running - 1 ))
    fi
  done < "$rows"
  while [[ $running -gt 0 ]]; do wait -n || failed=1; running=$(( running - 1 )); done
  [[ $failed -eq 0 ]] || { echo "error: some recordings failed (see above)" >&2; exit 1; }
}

synth_motion() {   # NAME SEED: the motion follows the clean speech (babble must not make the speaker gesture)
  local source="$out_dir/Clean/$1.wav"
  [[ -f "$source" ]] || source="$out_dir/Audio/$1.wav"
  "$GESTUREGEN" synth "$source" -o "$out_dir/Motion/$1.bvh" --seed "$2" --force >/dev/null
}

summary() {
  awk -F'\t' 'NR == 1 { for (i = 1; i <= NF; i++) if ($i == "duration_s") c = i; next }
              { s += $c; n++ } END { printf "%d recordings, %.1f minutes of audio\n", n, s / 60 }' "$out_dir/corpus.tsv"
}

if [[ $motion_only -eq 1 ]]; then
  tsv="$out_dir/corpus.tsv"
  [[ -f "$tsv" ]] || { echo "error: $tsv not found (build the corpus first)" >&2; exit 1; }
  gesturegen_binary
  rows="$(mktemp)"
  trap 'rm -f "$rows"' EXIT
  awk -F'\t' 'NR == 1 { for (i = 1; i <= NF; i++) { if ($i == "name") a = i; if ($i == "seed") b = i }
                        if (!a || !b) { print "no name/seed columns" > "/dev/stderr"; exit 1 }; next }
              { print $a "\t" $b }' "$tsv" > "$rows"
  while IFS=$'\t' read -r name _; do
    [[ -f "$out_dir/Audio/$name.wav" ]] || { echo "error: $out_dir/Audio/$name.wav (listed in $tsv) is missing" >&2; exit 1; }
  done < "$rows"
  mkdir -p "$out_dir/Motion"
  rm -f "$out_dir"/Motion/*.bvh
  for_rows synth_motion "$rows"
  echo "motion re-synthesised: $(summary)"
  exit 0
fi

command -v sox >/dev/null 2>&1 && command -v soxi >/dev/null 2>&1 || {
  echo "error: sox not found; install with: apt-get install sox" >&2
  exit 1
}

# ---- Voices -------------------------------------------------------------------------------------------
# espeak-ng: "en" is the same voice as en-gb, so 8 accents; the variants of espeak-ng-data/voices/!v that
# sound like a person (not the robot, demonic, whisper, croak or child-like ones).
espeak_accents=(en-us en-gb en-gb-scotland en-gb-x-rp en-gb-x-gbclan en-gb-x-gbcwmd en-029 en-us-nyc)
espeak_variants=(m1 m2 m3 m4 m5 m6 m7 m8 f1 f2 f3 f4 f5 klatt klatt2 klatt3 klatt4 Alicia Annie linda steph
  edward grandpa grandma Andy Mike Michael adam anika aunty belinda david john paul rob robert shelby travis
  victor Alex Andrea Denis Gene Jacky norbert quincy)
# The other voices, engine:voice, and the Debian packages each needs.
other_voices=(flite:kal flite:kal16 flite:awb flite:rms flite:slt festival:kal_diphone festival:ked_diphone
  festival:cmu_us_slt_arctic_hts pico:en-US pico:en-GB)
package_of() {
  case "$1" in
    espeak-ng*) echo espeak-ng ;;
    flite:*) echo flite ;;
    festival:kal_diphone) echo "festival festvox-kallpc16k" ;;
    festival:ked_diphone) echo "festival festvox-kdlpc16k" ;;
    festival:cmu_us_slt_arctic_hts) echo "festival festvox-us-slt-hts" ;;
    pico:*) echo "libttspico-utils (non-free)" ;;
  esac
}
festival_helper="$repo/scripts/festival-say.scm"

flite_voices="" festival_voices=""
if command -v flite >/dev/null 2>&1; then flite_voices=" $(flite -lv | sed 's/^Voices available://') "; fi
if command -v festival >/dev/null 2>&1 && [[ -f "$festival_helper" ]]; then
  festival_voices=" $(festival -b '(print (voice.list))' 2>/dev/null | tr -d '()') "
fi
voice_installed() {
  case "$1" in
    espeak-ng) command -v espeak-ng >/dev/null 2>&1 ;;
    flite:*) [[ "$flite_voices" == *" ${1#flite:} "* ]] ;;
    festival:*) [[ "$festival_voices" == *" ${1#festival:} "* ]] ;;
    pico:*) command -v pico2wave >/dev/null 2>&1 ;;
  esac
}
have_espeak=0
voice_installed espeak-ng && have_espeak=1
voices=()             # the available voices other than espeak-ng
missing=()
[[ $have_espeak -eq 1 ]] || missing+=(espeak-ng)
for v in "${other_voices[@]}"; do
  if voice_installed "$v"; then voices+=("$v"); else missing+=("$v"); fi
done
if [[ ${#missing[@]} -gt 0 ]]; then
  pkgs=$(for v in "${missing[@]}"; do package_of "$v"; done | tr ' ' '\n' | grep -v '^(non-free)$' | sort -u | tr '\n' ' ' | sed 's/ $//')
  if [[ $allow_missing -eq 0 ]]; then
    echo "error: TTS voices not installed: ${missing[*]}" >&2
    nonfree=""; [[ $pkgs == *libttspico* ]] && nonfree=" (libttspico-utils is in Debian's non-free section)"
    echo "       install with: apt-get install $pkgs$nonfree," >&2
    echo "       or pass --allow-missing-voices to build the corpus without them" >&2
    exit 1
  fi
  echo "warning: skipping the voices that are not installed: ${missing[*]} (packages: $pkgs)" >&2
  [[ $have_espeak -eq 1 || ${#voices[@]} -gt 0 ]] || { echo "error: no TTS voice installed" >&2; exit 1; }
fi
# The deck that recordings draw their voice from: every other voice once, espeak-ng 0.6 times as often as
# all of them together (6 in a deck of 16 when every voice is installed), so at most ~40 % of recordings.
deck_voices=("${voices[@]}")
if [[ $have_espeak -eq 1 ]]; then
  n=$(( (${#voices[@]} * 6 + 5) / 10 )); [[ $n -ge 1 ]] || n=1
  for (( j = 0; j < n; j++ )); do deck_voices+=(espeak-ng); done
fi
babble_voices=("${voices[@]}")           # babble: every voice equally, espeak-ng once
[[ $have_espeak -eq 1 ]] && babble_voices+=(espeak-ng)

mapfile -t sentences < <(grep -v '^#' "$repo/scripts/demo-sentences.txt" | grep -v '^[[:space:]]*$')
[[ ${#sentences[@]} -gt 0 ]] || { echo "error: scripts/demo-sentences.txt: no sentences" >&2; exit 1; }

[[ $motion -eq 1 ]] && gesturegen_binary

mkdir -p "$out_dir/Audio" "$out_dir/Clean"
[[ $motion -eq 1 ]] && mkdir -p "$out_dir/Motion"
for sub in Audio Motion; do
  if [[ $force -eq 0 && -d "$out_dir/$sub" && -n "$(ls -A "$out_dir/$sub")" ]]; then
    echo "error: $out_dir/$sub is not empty (pass --force to replace its contents)" >&2
    exit 1
  fi
done
rm -f "$out_dir"/Audio/*.wav "$out_dir"/Clean/*.wav "$out_dir"/Motion/*.bvh "$out_dir/corpus.tsv"

# ---- Randomness and arithmetic ------------------------------------------------------------------------
# A 31-bit LCG (glibc constants) in plain shell arithmetic: deterministic on every machine, unlike awk's
# rand(). `next` leaves 23 random bits in R (the state's top bits: its low bits have short periods).
rng=0
next() { rng=$(( (rng * 1103515245 + 12345) % 2147483648 )); R=$(( rng >> 8 )); }
pick() { next; R=$(( R * $1 >> 23 )); }                       # R := uniform integer in [0, $1)
uniform() { next; F=$(awk -v r="$R" -v lo="$1" -v hi="$2" 'BEGIN { printf "%.3f", lo + (hi - lo) * r / 8388608 }'); }
calc() { awk "BEGIN { printf \"${2:-%.4f}\", $1 }"; }         # calc EXPR [FORMAT]
lt() { awk -v a="$1" -v b="$2" 'BEGIN { exit !(a < b) }'; }
rms_db() { sox "$1" -n stats 2>&1 | awk '$1 == "RMS" && $2 == "lev" { print $4 }'; }
# ENGINE and VOICE of a deck slot: "engine:voice", or espeak-ng with a drawn accent and variant.
voice_of() {
  if [[ $1 == espeak-ng ]]; then
    ENGINE=espeak-ng
    pick ${#espeak_accents[@]}; VOICE=${espeak_accents[$R]}
    pick ${#espeak_variants[@]}; VOICE="$VOICE+${espeak_variants[$R]}"
  else
    ENGINE=${1%%:*}; VOICE=${1#*:}
  fi
}

# Each engine's normal rate and pitch: espeak-ng 175 words/min; flite, festival diphone voices: their mean
# F0 target in Hz (kal ≈ 95, awb 130, slt 165, festival kal/ked 105); pico: pitch level 100 %.
pitch_base() {
  case "$1" in
    flite:kal|flite:kal16) echo 95 ;; flite:awb) echo 130 ;; flite:slt) echo 165 ;;
    festival:kal_diphone|festival:ked_diphone) echo 105 ;;
    pico:*) echo 100 ;;
    *) echo - ;;
  esac
}

# ---- Plan every recording first (cheap, sequential, so the seed fixes everything), then render in parallel.
plan="$out_dir/.plan.tsv"
: > "$plan"
rng=$seed
total=0
target=$(calc "$minutes * 60" %d)
index=0
deck=()
while [[ $total -lt $target ]]; do
  index=$(( index + 1 ))
  name=$(printf 'Recording_%03d' "$index")
  if [[ ${#deck[@]} -eq 0 ]]; then                            # a fresh, shuffled deck (Fisher–Yates)
    deck=("${deck_voices[@]}")
    for (( j = ${#deck[@]} - 1; j > 0; j-- )); do
      pick $(( j + 1 )); tmp=${deck[$j]}; deck[$j]=${deck[$R]}; deck[$R]=$tmp
    done
  fi
  slot=${deck[0]}; deck=("${deck[@]:1}")
  voice_of "$slot"; engine=$ENGINE; voice=$VOICE
  uniform 0.75 1.25; speed=$F                                 # speed factor, 1 = the engine's normal rate
  pick 60; espeak_pitch=$(( 20 + R ))                         # espeak-ng pitch 0–99
  uniform -4 4; semitones=$F                                  # other engines: semitones from their normal
  base=$(pitch_base "$slot")
  case "$engine:$base" in
    espeak-ng:*) pitch="p$espeak_pitch" ;;
    *:-) pitch=- ;;
    pico:*) pitch="$(calc "$base * 2 ^ ($semitones / 12)" %.0f)%" ;;
    *) pitch="$(calc "$base * 2 ^ ($semitones / 12)" %.0f)Hz" ;;
  esac
  pick 41; length=$(( 40 + R ))                               # seconds of speech and pauses to aim for
  pick ${#sentences[@]}; first=$R                             # read consecutive sentences from here
  uniform 0.3 4.0; lead=$F                                    # silence before the first word
  uniform 0.3 4.0; tail=$F
  uniform -30 -1; peak=$F                                     # final peak level, dBFS
  reverb=none
  pick 100
  if [[ $R -lt 40 ]]; then                                    # a room: reverberance %, HF damping %,
    uniform 10 80; rv=$F; pick 61; damp=$(( 20 + R ))         # room scale %, stereo depth, pre-delay ms,
    pick 81; room=$(( 20 + R )); pick 41; pre=$R              # wet gain dB
    uniform -6 0; wet=$F
    reverb="reverb $rv $damp $room 100 $pre $wet"
  fi
  band=full
  pick 100
  if [[ $R -lt 15 ]]; then band=telephone                     # 8 kHz, 300–3400 Hz
  elif [[ $R -lt 30 ]]; then band=16khz                       # wide-band VoIP / ASR rate
  fi
  noise=none babble=none
  pick 100; n=$R
  if [[ $n -lt 40 || ( $n -ge 50 && $n -lt 60 ) ]]; then      # 40 % noise only, 10 % noise and babble
    kinds=(whitenoise pinknoise brownnoise); pick 3; kind=${kinds[$R]}
    uniform 5 30; noise="$kind:$F"                            # SNR against the speech's RMS, dB
  else
    # The rest: a faint floor, so that no recording has digital silence. At most 70 + peak dB below the
    # speech (whose RMS is about 18 dB below the peak), so that it stays above ≈ −88 dBFS RMS and the
    # 16-bit output does not round it away.
    kinds=(whitenoise pinknoise); pick 2; kind=${kinds[$R]}
    uniform 35 "$(calc "$peak < -5 ? 70 + $peak : 65" %.3f)"; noise="$kind:$F"
  fi
  if [[ $n -ge 40 && $n -lt 60 ]]; then                       # 10 % babble only
    pick 4; talkers=$(( 2 + R )); uniform 5 20; babble="$talkers:-$F"  # voices, level against the speech, dB
  fi
  pick 100
  if [[ $R -lt 10 ]]; then                                    # mains hum, 50 or 60 Hz and harmonics
    pick 2; hz=$(( 50 + 10 * R )); uniform 15 35
    if [[ $noise == none ]]; then noise="hum$hz:$F"; else noise="$noise+hum$hz:$F"; fi
  fi
  clipping=none
  pick 100
  if [[ $R -lt 10 ]]; then uniform 1 6; clipping=$F; fi       # dB driven past full scale
  pick 1000000; rec_seed=$R
  printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$name" "$engine" "$voice" \
    "$speed" "$pitch" "$length" "$first" "$lead" "$tail" "$peak" "$reverb" "$band" "$noise" "$babble" \
    "$clipping" "$rec_seed" >> "$plan"
  total=$(( total + length ))
done

# ---- Rendering ----------------------------------------------------------------------------------------
# Synthesise the queued sentences q_text[i] at q_speed[i] (factor), q_pitch[i] (engine value or -) and
# q_gap[i] (espeak-ng word gap) into q_out[i], with engine $1 and voice $2.
synth_queue() {
  local engine="$1" voice="$2" i text
  if [[ $engine == festival ]]; then
    local job="${q_out[0]%.wav}.scm"
    printf '(gg-voice "%s")\n' "$voice" > "$job"
    for i in "${!q_text[@]}"; do
      text=${q_text[$i]//\\/\\\\}; text=${text//\"/\\\"}
      local f0=nil; [[ ${q_pitch[$i]} != - ]] && f0=${q_pitch[$i]}
      printf '(gg-say "%s" %s %s "%s")\n' "$text" "${q_speed[$i]}" "$f0" "${q_out[$i]}" >> "$job"
    done
    festival -b "$festival_helper" "$job" >/dev/null
    return
  fi
  for i in "${!q_text[@]}"; do
    text=${q_text[$i]}
    case "$engine" in
      espeak-ng)
        espeak-ng -v "$voice" -s "$(calc "175 * ${q_speed[$i]}" %.0f)" -p "${q_pitch[$i]}" -g "${q_gap[$i]}" \
          -w "${q_out[$i]}" "$text" ;;
      flite)
        local f0=(); [[ ${q_pitch[$i]} != - ]] && f0=(--setf "int_f0_target_mean=${q_pitch[$i]}")
        flite -voice "$voice" --setf "duration_stretch=$(calc "1 / ${q_speed[$i]}")" "${f0[@]}" -t "$text" \
          -o "${q_out[$i]}" ;;
      pico)
        text=${text//&/and}; text=${text//</}; text=${text//>/}
        pico2wave -l "$voice" -w "${q_out[$i]}" \
          "<speed level='$(calc "100 * ${q_speed[$i]}" %.0f)'><pitch level='${q_pitch[$i]}'>$text</pitch></speed>" ;;
    esac
  done
}

# Read sentences aloud from sentence $4 on until $5 seconds are filled; the pieces (each sentence, trimmed
# of the engine's own silence, at 44.1 kHz float, followed by its pause) go to the array `pieces`, the
# seconds of speech to `speech_s`. $1: main (the planned per-sentence variation and pauses) or babble
# (steady rate, short gaps); $2 engine, $3 voice, $6 speed factor, $7 pitch (pNN, NNNHz, NNN% or -),
# $8 file prefix. Uses the subshell's rng.
read_aloud() {
  local mode="$1" engine="$2" voice="$3" i="$4" length="$5" speed="$6" pitch="$7" prefix="$8"
  local spoken=0 k=0 c n base="${pitch//[^0-9.]/}" unit="${pitch//[0-9.]/}"
  pieces=() speech_s=0
  while lt "$spoken" "$length"; do
    n=1; [[ $engine == festival ]] && n=$(( k == 0 ? 12 : 6 ))   # festival: a batch per process
    q_text=() q_speed=() q_pitch=() q_gap=() q_out=() q_pause=() q_gain=()
    for (( c = 0; c < n; c++ )); do
      q_text+=("${sentences[$(( (i + c) % ${#sentences[@]} ))]}")
      q_out+=("$prefix-raw$(( k + c )).wav")
      if [[ $mode == main ]]; then
        pick 25; q_speed+=("$(calc "$speed * (0.88 + $R / 100)")")            # ±12 % per sentence
        pick 21; local jitter=$(( R - 10 ))                                    # espeak-ng ±10, others ±1 st
        pick 4; q_gap+=("$R")                                                  # espeak-ng word gap, 10 ms
        pick 41; q_gain+=("$(calc "($R - 20) / 10" %.1f)")                     # ±2 dB per sentence
        pick 100
        if [[ $R -lt 65 ]]; then uniform 0.1 0.6                               # between sentences of one thought
        elif [[ $R -lt 92 ]]; then uniform 0.6 1.8                             # a breath, a new point
        else uniform 2.0 5.0                                                   # thinking, or a long silence
        fi
        q_pause+=("$F")
      else
        jitter=0; q_speed+=("$speed"); q_gap+=(0); q_gain+=(0)
        uniform 0.05 0.4; q_pause+=("$F")
      fi
      case "$unit" in
        p) local p=$(( base + jitter )); (( p < 0 )) && p=0; q_pitch+=("$p") ;;
        Hz|%) q_pitch+=("$(calc "$base * 2 ^ ($jitter / 120)" %.0f)") ;;
        *) q_pitch+=(-) ;;
      esac
    done
    i=$(( i + n ))
    synth_queue "$engine" "$voice"
    for (( c = 0; c < n; c++ )); do
      lt "$spoken" "$length" || break
      [[ -s "${q_out[$c]}" ]] || { echo "error: $engine $voice gave no audio for: ${q_text[$c]}" >&2; return 1; }
      local piece="$prefix-s$k.wav"
      sox "${q_out[$c]}" -r 44100 -c 1 -e floating-point -b 32 "$piece" \
        silence 1 0.005 -60d reverse silence 1 0.005 -60d reverse gain "${q_gain[$c]}" pad 0 "${q_pause[$c]}"
      local d; d=$(soxi -D "$piece")
      pieces+=("$piece")
      spoken=$(calc "$spoken + $d" %.6f)
      speech_s=$(calc "$speech_s + $d - ${q_pause[$c]}" %.6f)
      k=$(( k + 1 ))
    done
    rm -f "$prefix"-raw*
  done
}

render() {
  local name="$1" engine="$2" voice="$3" speed="$4" pitch="$5" length="$6" first="$7" lead="$8" tail="$9"
  local peak="${10}" reverb="${11}" band="${12}" noise="${13}" babble="${14}" clipping="${15}" rec_seed="${16}"
  work=$(mktemp -d)                                           # not local: the subshell's EXIT trap needs it
  trap 'rm -rf "$work"' EXIT
  rng=$rec_seed
  sox -n -r 44100 -c 1 -e floating-point -b 32 "$work/lead.wav" trim 0 "$lead"
  sox -n -r 44100 -c 1 -e floating-point -b 32 "$work/tail.wav" trim 0 "$tail"
  read_aloud main "$engine" "$voice" "$first" "$length" "$speed" "$pitch" "$work/main"
  # Speech at a fixed headroom, so that reverb, babble and noise never reach full scale in the float files.
  sox "$work/lead.wav" "${pieces[@]}" "$work/tail.wav" "$work/speech.wav" gain -n -12
  rm -f "${pieces[@]}"
  local dur speech_s_main="$speech_s"
  dur=$(soxi -D "$work/speech.wav")
  sox "$work/speech.wav" -r 44100 -c 1 -e signed-integer -b 16 "$out_dir/Clean/$name.wav" gain -n -3
  local fx=()
  [[ $reverb != none ]] && read -r -a fx <<< "$reverb"
  if [[ ${#fx[@]} -gt 0 ]]; then sox "$work/speech.wav" "$work/room.wav" "${fx[@]}"; else mv "$work/speech.wav" "$work/room.wav"; fi
  # The speech's RMS: the whole file's energy over the seconds of speech only (lead, tail and pauses are
  # silent before the noise goes in), so SNRs do not depend on how long the pauses are.
  local speech_db; speech_db=$(calc "$(rms_db "$work/room.wav") + 10 * log($dur / $speech_s_main) / log(10)")
  local mix=(-v 1 "$work/room.wav")
  if [[ $babble != none ]]; then
    local voices_n="${babble%%:*}" level="${babble#*:}" b streams=()
    for (( b = 0; b < voices_n; b++ )); do
      pick ${#babble_voices[@]}; local slot=${babble_voices[$R]}
      voice_of "$slot"; local bengine=$ENGINE bvoice=$VOICE
      uniform 0.85 1.15; local bspeed=$F
      local bpitch; bpitch=$(pitch_base "$slot"); [[ $bengine == espeak-ng ]] && bpitch=p50
      [[ $bpitch == - || $bpitch == p* ]] || { [[ $bengine == pico ]] && bpitch="$bpitch%" || bpitch="${bpitch}Hz"; }
      pick ${#sentences[@]}; local bfirst=$R
      uniform 0 1.5; local blead=$F
      read_aloud babble "$bengine" "$bvoice" "$bfirst" "$(calc "$dur - $blead" %.3f)" "$bspeed" "$bpitch" "$work/b$b"
      sox -n -r 44100 -c 1 -e floating-point -b 32 "$work/b${b}lead.wav" trim 0 "$blead"
      sox "$work/b${b}lead.wav" "${pieces[@]}" "$work/b$b.wav" trim 0 "$dur" gain -n -20
      rm -f "${pieces[@]}" "$work/b${b}lead.wav"
      # every talker at the same RMS (−30 dBFS, so that 5 of them stay well below full scale)
      streams+=(-v "$(calc "10 ^ ((-30 - $(rms_db "$work/b$b.wav")) / 20)" %.6g)" "$work/b$b.wav")
    done
    sox -m "${streams[@]}" "$work/babble.wav" "${fx[@]}"
    mix+=(-v "$(calc "10 ^ (($speech_db + $level - $(rms_db "$work/babble.wav")) / 20)" %.6g)" "$work/babble.wav")
  fi
  if [[ $noise != none ]]; then
    local part parts; IFS=+ read -r -a parts <<< "$noise"
    for part in "${parts[@]}"; do
      local kind="${part%%:*}" snr="${part#*:}" file="$work/${part%%:*}.wav"
      if [[ $kind == hum* ]]; then                              # the mains frequency and 3 harmonics
        local hz=${kind#hum} w=()
        for _ in 1 2 3 4; do uniform 0.05 1; w+=("$F"); done
        sox -r 44100 -c 4 -n -c 1 -e floating-point -b 32 "$file" synth "$dur" sine "$hz" sine $(( 2 * hz )) \
          sine $(( 3 * hz )) sine $(( 4 * hz )) remix -m "1v${w[0]},2v${w[1]},3v${w[2]},4v${w[3]}"
      else
        # sox -R seeds every noise the same way: start at a different point of it for each recording.
        uniform 0 20; local offset=$F
        sox -n -r 44100 -c 1 -e floating-point -b 32 "$file" synth "$(calc "$dur + $offset" %.6f)" "$kind" \
          trim "$offset" gain -n -20
      fi
      mix+=(-v "$(calc "10 ^ (($speech_db - $snr - $(rms_db "$file")) / 20)" %.6g)" "$file")
    done
  fi
  if [[ ${#mix[@]} -gt 3 ]]; then sox -m "${mix[@]}" "$work/mix.wav" trim 0 "$dur"; else mv "$work/room.wav" "$work/mix.wav"; fi
  # The recording chain: clipping (a preamp driven too hard), the channel's band, then the level.
  local chain=()
  [[ $clipping != none ]] && chain+=(gain -n 0 gain "$clipping" gain -6)
  case "$band" in
    telephone) chain+=(rate 8000 sinc 300-3400 rate 44100) ;;
    16khz) chain+=(rate 16000 rate 44100) ;;
  esac
  sox "$work/mix.wav" -r 44100 -c 1 -e signed-integer -b 16 "$work/final.wav" "${chain[@]}" gain -n "$peak"
  mv "$work/final.wav" "$out_dir/Audio/$name.wav"
  [[ $motion -eq 1 ]] && synth_motion "$name" "$rec_seed"
  rm -rf "$work"
  echo "$name done" >&2
}
for_rows render "$plan"

{
  printf 'name\tengine\tvoice\trate\tpitch\ttarget_s\tfirst_sentence\tlead_s\ttail_s\tpeak_dbfs\treverb\tband\tnoise\tbabble\tclipping\tseed\tduration_s\n'
  while IFS=$'\t' read -r -a row; do
    printf '%s\t' "${row[@]}"
    soxi -D "$out_dir/Audio/${row[0]}.wav"
  done < "$plan"
} > "$out_dir/corpus.tsv"
rm -f "$plan"
summary
