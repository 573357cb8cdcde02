#!/usr/bin/env bash
# Dequantised runs end to end: `height2normal --dequantize off` against `on` (streamed) on a
# 4096 x 4096 8-bit map of smooth sines (written here by a few lines of Python: `procedural`
# writes 16-bit heights) and on a 16-bit noise map (`procedural noise --frequency 8 --octaves
# 4`), --strength 30, the default wrap; medians of BENCH_REPEATS (default 7) interleaved runs,
# peak RSS from GNU time, and each run's ratio to `off` on the same map: of the medians, and
# paired (the median of each round's ratio to that round's `off`). Every output is a new
# file (removed, untimed, and `sync`ed first). OLD_BIN, when set, is timed beside the built
# binary (e.g. a build of an older commit, which dequantised the whole map in memory).
# BENCH_WARM=1 runs back to back instead (no removal, no `sync`): on a VM whose idle freed
# memory goes back to its host, a run's first touch of fresh memory costs far more after a
# pause (the `sync`) than right after another run, and a dequantised run touches ~50 MiB more.
#
#   scripts/bench-dequantize-stream.sh      BENCH_SIZE=1024 scripts/bench-dequantize-stream.sh
set -euo pipefail
cd "$(dirname "$0")/.."
SIZE=${BENCH_SIZE:-4096}
REPEATS=${BENCH_REPEATS:-7}
NEW=${NEW_BIN:-$PWD/target/release/bumpbake}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
[ -x "$NEW" ] || cargo build --release --quiet
python3 - "$SIZE" "$WORK/h8.png" <<'PY'
import math, struct, sys, zlib
n, path = int(sys.argv[1]), sys.argv[2]
def chunk(kind, data):
    return struct.pack('>I', len(data)) + kind + data + struct.pack('>I', zlib.crc32(kind + data))
rows = []
for y in range(n):
    sy = 0.2 * math.sin(2 * math.pi * 3 * y / n)
    rows.append(b'\0' + bytes(round(255 * (0.5 + 0.25 * math.sin(2 * math.pi * 2 * x / n) + sy)) for x in range(n)))
with open(path, 'wb') as f:
    f.write(b'\x89PNG\r\n\x1a\n' + chunk(b'IHDR', struct.pack('>IIBBBBB', n, n, 8, 0, 0, 0, 0))
            + chunk(b'IDAT', zlib.compress(b''.join(rows), 6)) + chunk(b'IEND', b''))
PY
"$NEW" procedural noise --size "$SIZE" --frequency 8 --octaves 4 -o "$WORK/n.png" \
    --height-out "$WORK/h16.png" >/dev/null 2>&1
bins=("new:$NEW")
[ -n "${OLD_BIN:-}" ] && bins+=("old:$OLD_BIN")
cases=(
    "8-bit sines, off|$WORK/h8.png off"
    "8-bit sines, on|$WORK/h8.png on"
    "16-bit noise, off|$WORK/h16.png off"
    "16-bit noise, on|$WORK/h16.png on"
)
declare -A times mems ratios off_now
# With OLD_BIN, the two binaries' `on` runs swap places every other round: a dequantised run
# right after another one gains about 2 % (the memory the first just freed), which would
# otherwise always favour the binary run second. (`off` keeps its order: its ratio pairs with
# the built binary's `off`, run first.)
reversed=()
for ((i = ${#bins[@]} - 1; i >= 0; i--)); do reversed+=("${bins[i]}"); done
for ((r = 0; r < REPEATS; r++)); do
    for c in "${cases[@]}"; do
        order=("${bins[@]}")
        if [[ $c == *" on" ]] && ((r % 2 == 1)); then order=("${reversed[@]}"); fi
        for b in "${order[@]}"; do
            name=${b%%:*} bin=${b#*:} label=${c%%|*} args=${c#*|}
            read -r input mode <<<"$args"
            # An output of its own for each case and binary: back to back, a run replaces the
            # previous round's output of the same run, never another case's (replacing the
            # 14 MB output of the 8-bit `off` cost an `on` run writing the same name about 5 %).
            out="$WORK/out_${name}_${label//[^a-z0-9]/_}.png"
            if [ -z "${BENCH_WARM:-}" ]; then
                rm -f "$out"
                sync
            fi
            # Wall time to the nanosecond (GNU time's %e has 10 ms steps), peak RSS from time.
            start=$(date +%s.%N)
            /usr/bin/time -f "%M" -o "$WORK/t" "$bin" height2normal "$input" -o "$out" \
                --strength 30 --dequantize "$mode" >/dev/null 2>&1
            s=$(echo "$(date +%s.%N) - $start" | bc -l)
            kb=$(tail -1 "$WORK/t")
            times["$label|$name"]+="$s "
            mems["$label|$name"]+="$kb "
            # Each run's ratio to this round's `off` of the built binary on the same map (run
            # earlier in the round, one to three runs before): the medians of these pair runs
            # a few seconds apart, so a host that slows down for a minute moves both sides of a
            # ratio alike. (`off` always runs first in a round: a bias that order brings is not
            # cancelled.)
            [ "$mode/$name" = off/new ] && off_now[$input]=$s
            ratios["$label|$name"]+="$(echo "$s / ${off_now[$input]}" | bc -l) "
        done
    done
done
median() { tr ' ' '\n' | { grep -v '^$' || true; } | sort -g | awk '{a[NR]=$1} END {print a[int((NR + 1) / 2)]}'; }
echo "$SIZE x $SIZE, $(nproc) cores, medians of $REPEATS, load $(cut -d' ' -f1 /proc/loadavg)$([ -n "${BENCH_WARM:-}" ] && echo ', back to back')"
echo
echo "| case | binary | wall s | peak MiB | x off | x off, paired |"
echo "| --- | --- | --- | --- | --- | --- |"
for c in "${cases[@]}"; do
    label=${c%%|*}
    for b in "${bins[@]}"; do
        name=${b%%:*}
        t=$(echo "${times[$label|$name]}" | median)
        m=$(echo "${mems[$label|$name]}" | median)
        off=$(echo "${times[${label%, *}, off|new]}" | median)
        paired=$(echo "${ratios[$label|$name]}" | median)
        printf '| %s | %s | %.3f | %.0f | %.2f | %.2f |\n' "$label" "$name" "$t" "$((m / 1024))" \
            "$(echo "$t / $off" | bc -l)" "$paired"
    done
done
