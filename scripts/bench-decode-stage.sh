#!/usr/bin/env bash
# Where the streamed height2normal path should decode (DecodeStage): inline in the band producer,
# a thread of its own beside THREADS - 1 workers, or beside THREADS workers (one thread over
# --threads, what it did first), on 1 and 2 threads: wall time and CPU time (user + sys), medians
# of REPEATS (default 5) interleaved runs, the outputs compared byte for byte.
#
#   scripts/bench-decode-stage.sh [SIZE]     (default 4096; a 16-bit noise PNG and its TIFF)
set -euo pipefail
cd "$(dirname "$0")/.."
size=${1:-4096}
repeats=${REPEATS:-5}
cargo build --release --quiet
cargo build --release --quiet --example decode_stage --example height_formats
bin=$PWD/target/release/bumpbake
run=$PWD/target/release/examples/decode_stage
conv=$PWD/target/release/examples/height_formats
work=$PWD/target/bench-decode-stage
mkdir -p "$work" && cd "$work"
[[ -s h$size.png ]] || "$bin" procedural noise --size "$size" -o n.png --height-out "h$size.png" >/dev/null
[[ -s h$size.tif ]] || "$conv" "h$size.png" "h$size.tif" "h$size.exr"
printf 'cores: %s; load before: %s\n\n' "$(nproc)" "$(cut -d' ' -f1-3 /proc/loadavg)"
printf '| input (%d x %d, clamp) | threads | stage | wall s | CPU s |\n| --- | --- | --- | --- | --- |\n' "$size" "$size"
median() { sort -n | awk '{ v[NR] = $1 } END { print v[int((NR + 1) / 2)] }'; }
for input in "h$size.png" "h$size.tif"; do
  for t in 1 2; do
    stages=(inline thread beside)
    for s in "${stages[@]}"; do : >"$s.wall"; : >"$s.cpu"; done
    for ((r = 0; r < repeats; r++)); do
      for s in "${stages[@]}"; do
        /usr/bin/time -o time.txt -f '%e %U %S' "$run" "$input" "o-$s.png" "$t" "$s"
        read -r wall user sys <time.txt
        echo "$wall" >>"$s.wall"
        awk -v u="$user" -v s="$sys" 'BEGIN { print u + s }' >>"$s.cpu"
      done
      cmp -s o-inline.png o-thread.png && cmp -s o-inline.png o-beside.png ||
        { echo "outputs differ" >&2; exit 1; }
    done
    for s in "${stages[@]}"; do
      printf '| %s | %s | %s | %s | %s |\n' "$input" "$t" "$s" "$(median <"$s.wall")" "$(median <"$s.cpu")"
    done
  done
done
printf '\nload after: %s\n' "$(cut -d' ' -f1-3 /proc/loadavg)"
