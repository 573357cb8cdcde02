#!/usr/bin/env bash
# Batch benchmark: what one process converting a whole library costs against the same pixels in
# one image, and against one process per file.
#
#   scripts/bench-batch.sh          (run by `make bench`, after `cargo bench --bench bench`)
#
# Inputs, made once with bumpbake itself in a temporary folder (removed on exit):
#   h/m0.png .. h/m{FILES-1}.png  FILES tileable noise height maps, SIZE x SIZE, 16-bit grey
#                                 (`procedural noise --seed i`: realistic content, not flat);
#   big.png                       one noise height map of the same total pixels, side
#                                 sqrt(FILES) * SIZE (8192 at the defaults: exactly the default
#                                 --max-pixels, 2^26), its lattice frequency scaled by sqrt(FILES)
#                                 so its features have the small maps' size in pixels.
# Four ways of converting them, every one with the default settings (8-bit PNG, --filter auto,
# --threads = all cores):
#   batch     one `bumpbake batch m.toml --force --quiet` (a job: inputs "h/*.png",
#             output "out/{stem}_n.png");
#   many      one `bumpbake height2normal h/*.png --out-dir out2 --quiet`;
#   loop      a shell loop, one `bumpbake height2normal h/mI.png -o loop/mI_n.png` per file;
#   single    one `bumpbake height2normal big.png -o big_n.png`.
# Each runs REPEATS times, round-robin (batch, many, loop, single, batch, ...) so that noise on
# the machine falls on all of them alike; before each run its own outputs (only those: the last
# round's all stay for the comparison) are removed, untimed. Wall time of each run from bash's
# EPOCHREALTIME; the table shows the median and the range.
# Outputs of batch and many are then compared with the loop's, file for file (cmp): a mismatch
# makes the table meaningless and exits 1.
#
# Table: files, Mpx, median s, files/s, Mpx/s, Mpx/s as a fraction of the single image's, and
# the per-file overhead (t - t_single) / FILES in ms (the single image has the same pixels, so
# the rest is what splitting into files costs). Then the issue's targets, each with PASS or MISS:
# per-file overhead of batch < 3 ms; batch Mpx/s >= 90 % of the single image's; batch >= 3x
# faster than the shell loop.
#
# Environment:
#   BENCH_REPEATS=5   runs of each way (the median is shown)
#   BENCH_FILES=256   number of small maps (a perfect square: the big image is square)
#   BENCH_SIZE=512    side of each small map
#   BUMPBAKE=path     the binary (default target/release/bumpbake, built by cargo if missing)
# Needs bash 5, coreutils, cmp, python3 (arithmetic).
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$PWD

repeats=${BENCH_REPEATS:-5}
files=${BENCH_FILES:-256}
size=${BENCH_SIZE:-512}
for v in repeats files size; do
  if ! [[ ${!v} =~ ^[1-9][0-9]*$ ]]; then
    echo "bench-batch: $v must be a positive integer, not '${!v}'" >&2
    exit 2
  fi
done
root=$(python3 -c "import math; print(math.isqrt($files))")
if ((root * root != files)); then
  echo "bench-batch: BENCH_FILES=$files is not a perfect square (the big image is square)" >&2
  exit 2
fi
big_side=$((root * size))
big_pixels=$((big_side * big_side))

if [[ -n ${BUMPBAKE:-} ]]; then
  bin=$(realpath "$BUMPBAKE")
else
  bin=$repo/target/release/bumpbake
  [[ -x $bin ]] || cargo build --release --quiet
fi
[[ -x $bin ]] || { echo "bench-batch: no binary at $bin" >&2; exit 2; }

work=$(mktemp -d "${TMPDIR:-/tmp}/bench-batch.XXXXXX")
trap 'rm -rf "$work"' EXIT
cd "$work"

# The default --max-pixels is 2^26 (8192^2); a bigger single image needs it raised (it changes
# nothing else).
max_pixels=()
((big_pixels <= 1 << 26)) || max_pixels=(--max-pixels "$big_pixels")

cores=$(nproc)
echo "bench-batch: making $files height maps of $size x $size and one of $big_side x $big_side (16-bit noise) in $work" >&2
mkdir -p h gen
seq 0 $((files - 1)) | xargs -P "$cores" -I{} "$bin" procedural noise --size "$size" --seed {} \
  -o gen/n{}.png --height-out h/m{}.png >/dev/null
"$bin" procedural noise --size "$big_side" --frequency $((8 * root)) --seed 1 \
  "${max_pixels[@]}" -o gen/big_n.png --height-out big.png >/dev/null
rm -rf gen

cat >m.toml <<'EOF'
[[job]]
command = "height2normal"
inputs = "h/*.png"
output = "out/{stem}_n.png"
EOF

run_batch() { "$bin" batch m.toml --force --quiet; }
run_many() { "$bin" height2normal h/*.png --out-dir out2 --quiet; }
run_loop() {
  local i
  for ((i = 0; i < files; i++)); do
    "$bin" height2normal "h/m$i.png" -o "loop/m${i}_n.png"
  done
}
run_single() { "$bin" height2normal big.png -o big_n.png "${max_pixels[@]}"; }

# The per-file cost alone: the same three ways over FILES maps of 8 x 8, whose pixels cost
# next to nothing, so the time per file is the overhead (plan, hashing, opening, writing,
# renaming, scheduling; a process start for the loop).
mkdir -p t gen
seq 0 $((files - 1)) | xargs -P "$cores" -I{} "$bin" procedural noise --size 8 --seed {} \
  -o gen/t{}.png --height-out t/m{}.png >/dev/null
rm -rf gen
cat >tiny.toml <<'EOF'
[[job]]
command = "height2normal"
inputs = "t/*.png"
output = "tout/{stem}_n.png"
EOF
run_tiny_batch() { "$bin" batch tiny.toml --force --quiet; }
run_tiny_many() { "$bin" height2normal t/*.png --out-dir tout2 --quiet; }
run_tiny_loop() {
  local i
  for ((i = 0; i < files; i++)); do
    "$bin" height2normal "t/m$i.png" -o "tloop/m${i}_n.png"
  done
}

ways=(batch many loop single tiny_batch tiny_many tiny_loop)
declare -A times
echo "bench-batch: $repeats round(s) of: ${ways[*]} ($cores cores)" >&2
for ((r = 1; r <= repeats; r++)); do
  for way in "${ways[@]}"; do
    case $way in
      batch) rm -rf out .bumpbake-state*.json ;;
      many) rm -rf out2 ;;
      loop) rm -rf loop && mkdir loop ;;
      single) rm -f big_n.png ;;
      tiny_batch) rm -rf tout .bumpbake-state*.json ;;
      tiny_many) rm -rf tout2 ;;
      tiny_loop) rm -rf tloop && mkdir tloop ;;
    esac
    sync
    start=$EPOCHREALTIME
    "run_$way"
    end=$EPOCHREALTIME
    times[$way]+="$start:$end "
  done
  echo "bench-batch: round $r of $repeats done" >&2
done

# The outputs of the last round: batch and many must equal the loop's, byte for byte.
mismatch=0
for ((i = 0; i < files; i++)); do
  for other in out out2; do
    if ! cmp -s "loop/m${i}_n.png" "$other/m${i}_n.png"; then
      echo "bench-batch: MISMATCH: $other/m${i}_n.png differs from loop/m${i}_n.png (or is missing)" >&2
      mismatch=1
    fi
  done
done
for other in out out2; do
  count=$(find "$other" -name '*.png' | wc -l)
  if ((count != files)); then
    echo "bench-batch: MISMATCH: $other has $count PNG outputs, expected $files" >&2
    mismatch=1
  fi
done
if ((mismatch)); then
  echo "bench-batch: outputs differ between the ways: the timings compare different work" >&2
  exit 1
fi

python3 - "$files" "$size" "$big_side" "$repeats" "$cores" \
  "${times[batch]}" "${times[many]}" "${times[loop]}" "${times[single]}" \
  "${times[tiny_batch]}" "${times[tiny_many]}" "${times[tiny_loop]}" <<'EOF'
import statistics, sys

files, size, big, repeats, cores = map(int, sys.argv[1:6])
names = ["batch", "many", "loop", "single"]
runs = {}
for name, text in zip(names + ["tiny_batch", "tiny_many", "tiny_loop"], sys.argv[6:13]):
    runs[name] = [float(e) - float(s) for s, e in (p.split(":") for p in text.split())]
med = {n: statistics.median(v) for n, v in runs.items()}
mpx = files * size * size / 1e6
t1 = med["single"]
rate1 = mpx / t1
label = {
    "batch": "`batch m.toml --force --quiet` (1 process)",
    "many": "`height2normal h/*.png --out-dir` (1 process)",
    "loop": f"shell loop ({files} processes)",
    "single": f"single image {big} x {big} (1 process)",
}
print(f"Batch benchmark: {files} height maps of {size} x {size} (16-bit noise) against one of "
      f"{big} x {big}; height2normal defaults (8-bit PNG, auto filter), {cores} cores; "
      f"median of {repeats} interleaved runs.")
print()
print("| way | files | Mpx | median s | files/s | Mpx/s | vs single Mpx/s | overhead ms/file | runs min-max s |")
print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
for n in names:
    t = med[n]
    nfiles = 1 if n == "single" else files
    over = "-" if n == "single" else f"{(t - t1) / files * 1e3:.2f}"
    print(f"| {label[n]} | {nfiles} | {mpx:.1f} | {t:.3f} | {nfiles / t:.1f} | {mpx / t:.1f} | "
          f"{mpx / t / rate1 * 100:.0f} % | {over} | {min(runs[n]):.3f}-{max(runs[n]):.3f} |")
print()
print(f"Per-file cost alone ({files} maps of 8 x 8, whose pixels cost next to nothing; median ms per file):")
print()
print("| way | ms per file |")
print("| --- | ---: |")
for n, text in [("tiny_batch", "`batch` (1 process)"), ("tiny_many", "`height2normal --out-dir` (1 process)"),
                ("tiny_loop", f"shell loop ({files} processes)")]:
    print(f"| {text} | {statistics.median(runs[n]) / files * 1e3:.2f} |")
print()
print("The overhead column above is (t - t_single) / files: negative where many files at once keep")
print("more cores busy than the single image, whose PNG inflate and deflate are one stream each.")
print()
over = (med["batch"] - t1) / files * 1e3
ratio = (mpx / med["batch"]) / rate1
speedup = med["loop"] / med["batch"]
speedup_many = med["loop"] / med["many"]
def verdict(ok):
    return "PASS" if ok else "MISS"
print("| target | measured | |")
print("| --- | ---: | --- |")
tiny = statistics.median(runs["tiny_batch"]) / files * 1e3
print(f"| batch per-file overhead < 3 ms | {over:.2f} ms against the single image; {tiny:.2f} ms per 8 x 8 file | {verdict(over < 3 and tiny < 3)} |")
print(f"| batch throughput >= 90 % of the single image's Mpx/s | {ratio * 100:.1f} % | {verdict(ratio >= 0.9)} |")
print(f"| batch >= 3x faster than the shell loop | {speedup:.2f}x (many-input form: {speedup_many:.2f}x) | {verdict(speedup >= 3)} |")
print()
print(f"Outputs of batch and of the many-input form are byte-identical to the loop's ({files} files, cmp).")
EOF
