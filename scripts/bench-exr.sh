#!/usr/bin/env bash
# OpenEXR output against 8-bit PNG output: `height2normal` of a 4096 x 4096 16-bit height map
# (smooth sines and detailed noise, --edge clamp) to .exr (ZIP, the default, and
# --exr-compression none) and to .png, and `decode` of the noise normal map to .exr; medians of
# BENCH_REPEATS (default 3) interleaved runs, peak RSS from GNU time, and the ratio of each
# case's time to the 8-bit PNG output of the same map. Every output is a new file (the previous
# one is removed, untimed, first, and the disk's writeback finished with `sync`): replacing a
# 200 MB file costs the run the freeing of its pages, about 0.06 s here, and its writeback
# competes with the next run's, both of which would be charged to whichever case came next. OLD_BIN, when
# set, is timed beside the built binary (e.g. a build of an older commit).
#
#   scripts/bench-exr.sh            BENCH_SIZE=1024 scripts/bench-exr.sh
set -euo pipefail
cd "$(dirname "$0")/.."
SIZE=${BENCH_SIZE:-4096}
REPEATS=${BENCH_REPEATS:-3}
NEW=${NEW_BIN:-$PWD/target/release/bumpbake}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
[ -x "$NEW" ] || cargo build --release --quiet
"$NEW" procedural sine --size "$SIZE" -o "$WORK/smooth_n.png" --height-out "$WORK/smooth_h.png" >/dev/null 2>&1
"$NEW" procedural noise --size "$SIZE" -o "$WORK/noise_n.png" --height-out "$WORK/noise_h.png" >/dev/null 2>&1
bins=("new:$NEW")
[ -n "${OLD_BIN:-}" ] && bins+=("old:$OLD_BIN")
cases=(
    "height2normal smooth -> exr|height2normal $WORK/smooth_h.png --edge clamp -o OUT.exr"
    "height2normal smooth -> exr none|height2normal $WORK/smooth_h.png --edge clamp -o OUT.exr --exr-compression none"
    "height2normal smooth -> png|height2normal $WORK/smooth_h.png --edge clamp -o OUT.png"
    "height2normal noise -> exr|height2normal $WORK/noise_h.png --edge clamp -o OUT.exr"
    "height2normal noise -> exr none|height2normal $WORK/noise_h.png --edge clamp -o OUT.exr --exr-compression none"
    "height2normal noise -> png|height2normal $WORK/noise_h.png --edge clamp -o OUT.png"
    "decode noise -> exr|decode $WORK/noise_n.png -o OUT.exr"
)
declare -A times mems sizes
for ((r = 0; r < REPEATS; r++)); do
    for c in "${cases[@]}"; do
        for b in "${bins[@]}"; do
            name=${b%%:*} bin=${b#*:} label=${c%%|*} args=${c#*|}
            out="$WORK/out_$name"
            rm -f "$out".*
            # Untimed: the disk's writeback of the previous output (up to 201 MB) is not
            # charged to this case.
            sync
            # An older binary may not know --exr-compression: skip what it refuses.
            # shellcheck disable=SC2086
            /usr/bin/time -f "%e %M" -o "$WORK/t" "$bin" ${args//OUT/$out} >/dev/null 2>&1 || continue
            read -r s kb < <(tail -1 "$WORK/t")
            times["$label|$name"]+="$s "
            mems["$label|$name"]+="$kb "
            ext=$(grep -o 'OUT\.[a-z]*' <<<"$args" | cut -d. -f2)
            sizes["$label|$name"]=$(stat -c %s "$out.$ext")
        done
    done
done
# (An empty list gives an empty median: `decode` has no PNG case to divide by.)
median() { tr ' ' '\n' | { grep -v '^$' || true; } | sort -g | awk '{a[NR]=$1} END {print a[int((NR + 1) / 2)]}'; }
echo "$SIZE x $SIZE, $(nproc) cores, medians of $REPEATS, load $(cut -d' ' -f1 /proc/loadavg)"
echo
echo "| case | binary | wall s | peak MiB | output MB | x the 8-bit PNG |"
echo "| --- | --- | --- | --- | --- | --- |"
for c in "${cases[@]}"; do
    label=${c%%|*}
    for b in "${bins[@]}"; do
        name=${b%%:*}
        [ -n "${times[$label|$name]:-}" ] || continue
        t=$(echo "${times[$label|$name]}" | median)
        m=$(echo "${mems[$label|$name]}" | median)
        # The same map's 8-bit PNG output by the same binary.
        png=${label%% ->*}
        p=$(echo "${times[$png -> png|$name]:-}" | median)
        ratio=$([ -n "$p" ] && [ "$label" != "${label#height2normal}" ] && echo "$t / $p" | bc -l || echo "")
        printf '| %s | %s | %.2f | %.0f | %.1f | %s |\n' "$label" "$name" "$t" "$((m / 1024))" \
            "$(echo "${sizes[$label|$name]} / 1000000" | bc -l)" "${ratio:+$(printf '%.2f' "$ratio")}"
    done
done
