#!/usr/bin/env bash
# bumpbake against normal-heights 0.1.2 on the peer's own case: a 4096 x 4096 8-bit grey height
# map, the peer's Sobel at `-s 6` against `--filter sobel --strength 48 --edge clamp` (the same
# normals up to the quantiser: scripts/peers.sh derives S = 8 s), both to 8-bit RGB PNG. Two
# maps: smooth `sine-64` (examples/peers.rs, `field`) and gradient noise (scripts/peers.sh's).
# RUNS (default 7) interleaved rounds; each round runs every command once on a fresh output
# file; medians, peak RSS from GNU time, and the ratio of the peer's median to bumpbake's.
#
#   scripts/bench-normal-heights.sh        (or: make bench-normal-heights; installs the peer
#                                            into target/peers first, through scripts/peers.sh's
#                                            install step, if it is missing)
set -euo pipefail
cd "$(dirname "$0")/.."
SIZE=${SIZE:-4096}
RUNS=${RUNS:-7}
BB=$PWD/target/release/bumpbake
HELPER=$PWD/target/release/examples/peers
PEER=$PWD/target/peers/bin/normal-heights
if [[ ! -x $PEER ]]; then
    CARGO_TARGET_DIR=$PWD/target/peers/build cargo install normal-heights --version 0.1.2 \
        --root "$PWD/target/peers" >&2
fi
cargo build --release --quiet --bin bumpbake --example peers
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
"$HELPER" field sine-64 "$SIZE" "$WORK/sine16.png" "$WORK/sine.png" >/dev/null
"$BB" procedural noise --size "$SIZE" -o "$WORK/nn.png" --height-out "$WORK/noise16.png" >/dev/null
"$HELPER" to8 "$WORK/noise16.png" "$WORK/noise.png"
declare -A times mems
tools=("bumpbake" "bumpbake --threads 1" "normal-heights -s 6")
for ((r = 0; r < RUNS; r++)); do
    for map in sine noise; do
        for tool in "${tools[@]}"; do
            out="$WORK/out.png"
            rm -f "$out"
            case $tool in
            bumpbake) cmd=("$BB" height2normal "$WORK/$map.png" -o "$out" --filter sobel --strength 48 --edge clamp) ;;
            "bumpbake --threads 1") cmd=("$BB" height2normal "$WORK/$map.png" -o "$out" --filter sobel --strength 48 --edge clamp --threads 1) ;;
            *) cmd=("$PEER" -s 6 "$WORK/$map.png" "$out") ;;
            esac
            /usr/bin/time -f "%e %M" -o "$WORK/t" "${cmd[@]}" >/dev/null 2>&1
            read -r s kb < <(tail -1 "$WORK/t")
            times["$map|$tool"]+="$s "
            mems["$map|$tool"]+="$kb "
        done
    done
done
median() { tr ' ' '\n' | grep -v '^$' | sort -g | awk '{a[NR]=$1} END {print a[int((NR + 1) / 2)]}'; }
echo "$SIZE x $SIZE 8-bit heights -> 8-bit RGB PNG, $(nproc) cores, medians of $RUNS interleaved rounds, load $(cut -d' ' -f1 /proc/loadavg)"
echo
echo "| map | tool | wall s | peak MiB | peer / this |"
echo "| --- | --- | --- | --- | --- |"
for map in sine noise; do
    peer=$(echo "${times[$map|normal-heights -s 6]}" | median)
    for tool in "${tools[@]}"; do
        t=$(echo "${times[$map|$tool]}" | median)
        m=$(echo "${mems[$map|$tool]}" | median)
        printf '| %s | %s | %.2f | %.0f | %.1f |\n' "$map" "$tool" "$t" "$((m / 1024))" "$(echo "$peer / $t" | bc -l)"
    done
done
