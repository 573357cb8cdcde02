#!/usr/bin/env bash
# TIFF and OpenEXR height maps -> 8-bit PNG normal maps, read whole (BEFORE: a bumpbake binary
# built before the TIFF and OpenEXR inputs streamed) against streamed (this tree's release
# build): wall time and peak resident memory, medians of REPEATS (default 3) interleaved runs.
# The README's "Streamed height2normal" TIFF/OpenEXR table.
#
#   BEFORE=/path/to/old/bumpbake scripts/bench-stream-inputs.sh [SIZE] [THREADS...]
#
# The inputs come from one `procedural noise` 16-bit PNG (examples/height_formats.rs): a 16-bit
# TIFF (deflate, horizontal predictor, strips of 16 rows), the same in 256 x 256 uncompressed
# tiles, and a half-float OpenEXR (ZIP, increasing lines). Default SIZE 4096, THREADS 1 2.
set -euo pipefail
cd "$(dirname "$0")/.."
size=${1:-4096}
shift || true
threads=("$@")
((${#threads[@]})) || threads=(1 2)
repeats=${REPEATS:-3}
: "${BEFORE:?set BEFORE to a bumpbake binary that reads TIFF and OpenEXR inputs whole}"
cargo build --release --quiet
cargo build --release --quiet --example height_formats
bin=$PWD/target/release/bumpbake
conv=$PWD/target/release/examples/height_formats
work=$PWD/target/bench-stream-inputs
mkdir -p "$work" && cd "$work"
[[ -s h$size.png ]] || "$bin" procedural noise --size "$size" -o n.png --height-out "h$size.png" >/dev/null
[[ -s strips$size.tif ]] || "$conv" "h$size.png" "strips$size.tif" "h$size.exr"
[[ -s tiles$size.tif ]] || { "$conv" "h$size.png" "tiles$size.tif" unused.exr tiles && rm -f unused.exr; }
printf 'cores: %s; load before: %s\n\n' "$(nproc)" "$(cut -d' ' -f1-3 /proc/loadavg)"
printf '| input (%d x %d) | threads | whole s | streamed s | whole MiB | streamed MiB |\n' "$size" "$size"
printf '| --- | --- | --- | --- | --- | --- |\n'
median() { sort -n | awk '{ v[NR] = $1 } END { print v[int((NR + 1) / 2)] }'; }
for input in "strips$size.tif" "tiles$size.tif" "h$size.exr"; do
  for t in "${threads[@]}"; do
    : >old.t; : >new.t; : >old.m; : >new.m
    for ((r = 0; r < repeats; r++)); do
      for side in old new; do
        exe=$bin
        [[ $side == old ]] && exe=$BEFORE
        /usr/bin/time -o time.txt -f '%e %M' "$exe" height2normal "$input" -o "o-$side.png" \
          --threads "$t" >/dev/null
        read -r secs kib <time.txt
        echo "$secs" >>"$side.t"
        echo $((kib / 1024)) >>"$side.m"
      done
      cmp -s o-old.png o-new.png || { echo "outputs differ on $input" >&2; exit 1; }
    done
    printf '| %s | %s | %s | %s | %s | %s |\n' "$input" "$t" "$(median <old.t)" "$(median <new.t)" \
      "$(median <old.m)" "$(median <new.m)"
  done
done
printf '\nload after: %s\n' "$(cut -d' ' -f1-3 /proc/loadavg)"
