#!/usr/bin/env bash
# Side-by-side run of bumpbake against its Rust peer, the normal-heights crate 0.1.2
# (../shared/reference/peers.md): same 8-bit height map, same stencil, strength, edges and
# convention; prints a Markdown table of time, peak memory and agreement of the two outputs.
#
#   scripts/peers.sh            (or: make peers)
#
# Environment: PEERS_SIZE (map side, default 4096), PEERS_RUNS (timed runs per tool, median
# reported, default 3), CARGO_TARGET_DIR (where bumpbake is built, default target), PEERS_GNU_TIME
# (GNU time for peak memory, default /usr/bin/time; empty: time with date, memory from --json).
# Needs network access once, to install the peer into target/peers (kept for later runs).
set -euo pipefail

cd "$(dirname "$0")/.."
ROOT=$PWD
SIZE=${PEERS_SIZE:-4096}
RUNS=${PEERS_RUNS:-3}
CARGO=${CARGO:-cargo}
TARGET=${CARGO_TARGET_DIR:-$ROOT/target}
PEER_ROOT=$ROOT/target/peers
PEER=$PEER_ROOT/bin/normal-heights
WORK=$ROOT/target/peers/work
BB=$TARGET/release/bumpbake
HELPER=$TARGET/release/examples/peers

say() { echo "peers: $*" >&2; }
die() {
    say "error: $*"
    exit 1
}

# 1. The peer, installed into a project-local root (never into ~/.cargo/bin).
if [[ ! -x $PEER ]]; then
    say "installing normal-heights 0.1.2 into $PEER_ROOT"
    # Its own build directory, so the peer's artefacts never mix with bumpbake's.
    if ! CARGO_TARGET_DIR=$PEER_ROOT/build $CARGO install normal-heights --version 0.1.2 \
        --locked --root "$PEER_ROOT"; then
        say "install with --locked failed; retrying without it"
        CARGO_TARGET_DIR=$PEER_ROOT/build $CARGO install normal-heights --version 0.1.2 \
            --root "$PEER_ROOT" || die "cannot install normal-heights 0.1.2 (network?)"
    fi
fi
[[ -x $PEER ]] || die "$PEER missing after install"
PEER_VERSION=$("$PEER" --version 2>&1 || true)
[[ $PEER_VERSION == *0.1.2* ]] || die "$PEER reports '$PEER_VERSION', expected 0.1.2"

# 2. bumpbake and the comparison helper (examples/peers.rs), release builds.
say "building bumpbake (release)"
$CARGO build --release --bin bumpbake --example peers >&2

# 3. The height map: gradient noise (16-bit), rounded to the 8 bits the peer reads.
mkdir -p "$WORK"
cd "$WORK"
say "generating a ${SIZE}x${SIZE} 8-bit height map in $WORK"
"$BB" procedural noise -o noise-normal.png --height-out height16.png --size "$SIZE" >/dev/null
"$HELPER" to8 height16.png height.png

# 4. Timing: whole processes (decode, compute, encode, write), median of $RUNS.
# With GNU time: wall seconds and peak RSS. Without it: wall seconds from date, peak RSS from
# bumpbake's --json summary, and none for the peer.
GNU_TIME=${PEERS_GNU_TIME-/usr/bin/time}
if [[ -n $GNU_TIME && -x $GNU_TIME ]]; then HAVE_TIME=1; else HAVE_TIME=0; fi

# measure NAME CMD... : runs CMD $RUNS times; sets WALL (median, s) and RSS (largest, MiB).
measure() {
    local name=$1
    shift
    local walls=() rss=0 i
    for ((i = 0; i < RUNS; i++)); do
        if ((HAVE_TIME)); then
            "$GNU_TIME" -f "%e %M" -o time.txt "$@" >run.out || die "$name failed"
            read -r w k <time.txt
            walls+=("$w")
            rss=$(awk -v a="$rss" -v k="$k" 'BEGIN { m = k / 1024; printf "%.0f", (m > a ? m : a) }')
        else
            local t0 t1
            t0=$(date +%s.%N)
            "$@" >run.out || die "$name failed"
            t1=$(date +%s.%N)
            walls+=("$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.2f", b - a }')")
            local j
            j=$(grep -o '"peak_rss_mib":[0-9.]*' run.out | cut -d: -f2 || true)
            rss=${j:-n/a}
        fi
    done
    WALL=$(printf '%s\n' "${walls[@]}" | sort -g | awk '{ a[NR] = $1 } END { print a[int((NR + 1) / 2)] }')
    RSS=$rss
    say "$name: median ${WALL} s of ${walls[*]}, peak ${RSS} MiB"
}

# The equivalent settings. normal-heights computes, per texel, normalize(gx, gy, 1 / s) with the
# unnormalised Sobel sums of h = code / 255: gx = -[(E - W) row sums 1, 2, 1], gy = -[(N - S)
# column sums 1, 2, 1], N being the row above. Multiplying by s: normalize(-8 s dh/dx, -8 s dh/dy_up,
# 1), since the Sobel sum of a unit ramp is 8. bumpbake's Sobel has unit ramp gain and
# n = normalize(-S dh/dx, -S dh/dy_up, 1) in the opengl convention, hence S = 8 s = 48, opengl
# (green = -dh/dy_up with y up the picture: the peer's -(N - S)), no X inversion (its red is
# -(E - W)), and clamp (it duplicates edge texels). Only the quantiser differs: the peer truncates,
# floor(255 (n + 1) / 2), bumpbake rounds.
S=6
BB_ARGS=(height2normal height.png --filter sobel --strength $((8 * S)) --edge clamp --convention opengl)
JSON=()
((HAVE_TIME)) || JSON=(--json)

measure "normal-heights" "$PEER" -s "$S" height.png peer.png
PEER_WALL=$WALL PEER_RSS=$RSS
((HAVE_TIME)) || PEER_RSS=n/a
measure "bumpbake" "$BB" "${BB_ARGS[@]}" -o bumpbake.png "${JSON[@]}"
BB_WALL=$WALL BB_RSS=$RSS
measure "bumpbake --threads 1" "$BB" "${BB_ARGS[@]}" -o bumpbake-t1.png --threads 1 "${JSON[@]}"
BB1_WALL=$WALL BB1_RSS=$RSS
"$BB" "${BB_ARGS[@]}" -o bumpbake.exr >/dev/null

# 5. Agreement: the peer's codes against bumpbake's 8-bit output (round against truncate), and
# against bumpbake's float output quantised by truncation (everything but the quantiser).
cmp -s bumpbake.png bumpbake-t1.png || die "bumpbake's output depends on the thread count"
A8=$("$HELPER" compare peer.png bumpbake.png) || die "comparison with bumpbake.png failed"
AF=$("$HELPER" compare peer.png bumpbake.exr) || die "comparison with bumpbake.exr failed"
# The timed map is smooth (8-bit terraces: many texels exactly flat); a rough one as well, steep
# everywhere, so that agreement is not an accident of few distinct slopes.
ROUGH=$((SIZE / 2))
say "agreement on a rough ${ROUGH}x${ROUGH} map"
"$BB" procedural noise -o rough-normal.png --height-out rough16.png --size "$ROUGH" \
    --frequency 64 --octaves 6 >/dev/null
"$HELPER" to8 rough16.png rough.png
"$PEER" -s "$S" rough.png rough-peer.png
BB_ROUGH=("${BB_ARGS[@]}")
BB_ROUGH[1]=rough.png
"$BB" "${BB_ROUGH[@]}" -o rough-bumpbake.png >/dev/null
"$BB" "${BB_ROUGH[@]}" -o rough-bumpbake.exr >/dev/null
R8=$("$HELPER" compare rough-peer.png rough-bumpbake.png) || die "rough comparison failed"
RF=$("$HELPER" compare rough-peer.png rough-bumpbake.exr) || die "rough comparison failed"
field() { tr ' ' '\n' <<<"$1" | sed -n "s/^$2=//p"; }
pct() { awk -v f="$1" 'BEGIN { printf "%.2f %%", 100 * f }'; }
size_mib() { awk -v b="$(stat -c %s "$1")" 'BEGIN { printf "%.1f", b / 1048576 }'; }

cat <<EOF

Peer comparison: ${SIZE} x ${SIZE} gradient-noise height map, 8-bit grey PNG, $(nproc) cores,
wall time median of ${RUNS} whole runs (decode, compute, encode, write).

| tool | command | wall s | peak MiB | output MiB |
| --- | --- | --- | --- | --- |
| normal-heights 0.1.2 | \`normal-heights -s $S in.png out.png\` | $PEER_WALL | $PEER_RSS | $(size_mib peer.png) |
| bumpbake | \`bumpbake ${BB_ARGS[*]/height.png/in.png} -o out.png\` | $BB_WALL | $BB_RSS | $(size_mib bumpbake.png) |
| bumpbake, 1 thread | same, \`--threads 1\` | $BB1_WALL | $BB1_RSS | $(size_mib bumpbake-t1.png) |

| agreement with normal-heights | map | max code diff | mean code diff | texels identical | texels differing |
| --- | --- | --- | --- | --- | --- |
| bumpbake 8-bit (rounds; the peer truncates) | timed | $(field "$A8" max) | $(field "$A8" mean) | $(pct "$(field "$A8" identical)") | $(field "$A8" differing) |
| bumpbake float (\`-o out.exr\`), truncated: floor(255 (n + 1) / 2) | timed | $(field "$AF" max) | $(field "$AF" mean) | $(pct "$(field "$AF" identical)") | $(field "$AF" differing) |
| bumpbake 8-bit | rough | $(field "$R8" max) | $(field "$R8" mean) | $(pct "$(field "$R8" identical)") | $(field "$R8" differing) |
| bumpbake float, truncated | rough | $(field "$RF" max) | $(field "$RF" mean) | $(pct "$(field "$RF" identical)") | $(field "$RF" differing) |

Timed map: \`procedural noise --size $SIZE\` (frequency 8, 4 octaves); rough map: \`--size $ROUGH
--frequency 64 --octaves 6\`; both rounded to 8 bits.

Per channel, texels where the peer's code is below / equal to / above bumpbake's 8-bit one:
R $(field "$A8" r), G $(field "$A8" g), B $(field "$A8" b).
EOF
