#!/usr/bin/env bash
# Byte-identity check: runs a fixed list of bumpbake commands with a baseline binary and with the
# current tree's binary and proves that a restructuring changed no output byte.
#
#   scripts/byte-identity.sh [BASE_REV]          (BASE_REV defaults to 7770967)
#
# 1. The baseline: BASE_REV is checked out with `git worktree add --detach` into
#    target/byte-identity/base-<rev> (reused when it is already there and built) and built with
#    `cargo build --release`, its CARGO_TARGET_DIR inside that directory, so the main build under
#    target/release is never touched.
# 2. The candidate: the current tree, `cargo build --release` (target/release/bumpbake, or
#    $CARGO_TARGET_DIR/release/bumpbake).
# 3. Every command of the list below runs with each binary, in its own empty directory
#    (target/byte-identity/run/{old,new}/<command name>/, the current directory of the run), with
#    the same relative paths, so file names printed in text output are the same on both sides.
#    Inputs are the fixtures (copied to run/{old,new}/fixtures) and files that earlier commands of
#    the list wrote with the SAME binary (encode reads height2normal's EXR, and so on).
# 4. Compared, per command: the exit code; the set of files written and each file, byte for byte
#    (cmp); stdout of every run without --json (only `check` prints text; the others print
#    nothing). Not compared: stderr (messages may be reworded; a note after the summary names the
#    commands whose stderr differs), and stdout of --json runs (its keys may be renamed on
#    purpose, and time_ms / peak_rss_mib / render_ms vary; a copy without those keys is kept as
#    .meta/<name>.stdout.stripped.json for a manual look). Error cases compare only exit codes.
#    Every command also has an expected exit code; if the baseline does not give it, the list
#    itself is wrong (a typo would otherwise "pass" as two identical failures), and that fails too.
#
# Prints one line per command (PASS, or DIFF and what differed), then a summary; exits 0 when
# everything is byte-identical, 1 on any difference, 2 when it cannot run (build failure, ...).
#
# Environment:
#   OLD_BIN=path   use this baseline binary instead of building BASE_REV
#   NEW_BIN=path   use this candidate binary instead of building the current tree
#   CMD_TIMEOUT=s  seconds allowed per command (default 120; a timeout is exit code 124)
#   CARGO=cargo    the cargo to build with
# Example without builds: OLD_BIN=/work/baseline/target/release/bumpbake NEW_BIN=... scripts/byte-identity.sh
#
# The work tree is target/byte-identity/run, emptied at the start and left for inspection
# (run/{old,new}/<name>/ outputs, run/{old,new}/.meta/<name>.{rc,out,err}). Needs bash, coreutils,
# cmp (diffutils), git and cargo for the builds, and python3 only to strip the JSON copies.
set -euo pipefail

cd "$(dirname "$0")/.."
ROOT=$(pwd -P)
BI=$ROOT/target/byte-identity
RUN=$BI/run
BASE_REV=${1:-7770967}
CARGO=${CARGO:-cargo}
CMD_TIMEOUT=${CMD_TIMEOUT:-120}
START=$SECONDS

say() { echo "byte-identity: $*" >&2; }
die() {
    say "error: $*"
    exit 2
}

# Absolute path of an executable given on the command line (relative to the caller's directory,
# which is where we started: resolve before anything else changes it).
abs_bin() {
    local p=$1
    [[ $p == /* ]] || p=$OLDPWD/$p
    [[ -f $p && -x $p ]] || die "$1 is not an executable file"
    realpath "$p"
}
# OLDPWD is the caller's directory after the `cd` above.
if [[ -n ${OLD_BIN:-} ]]; then OLD_BIN=$(abs_bin "$OLD_BIN"); fi
if [[ -n ${NEW_BIN:-} ]]; then NEW_BIN=$(abs_bin "$NEW_BIN"); fi

# ---------------------------------------------------------------------------------------------
# 1. Binaries
# ---------------------------------------------------------------------------------------------
rm -rf "$RUN"
mkdir -p "$BI"
if [[ -z ${OLD_BIN:-} ]]; then
    HASH=$(git -C "$ROOT" rev-parse --verify --quiet "$BASE_REV^{commit}") ||
        die "BASE_REV '$BASE_REV' is not a commit"
    SHORT=$(git -C "$ROOT" rev-parse --short "$HASH")
    WT=$BI/base-$SHORT
    if [[ -e $WT ]]; then
        # A usable worktree: its own top level (not /work/main's, which contains it) at HASH.
        top=$(git -C "$WT" rev-parse --show-toplevel 2>/dev/null || true)
        head=$(git -C "$WT" rev-parse HEAD 2>/dev/null || true)
        [[ $top == "$WT" && $head == "$HASH" ]] ||
            die "$WT exists but is not a worktree at $HASH; remove it (git worktree remove --force $WT) and rerun"
        say "reusing worktree $WT"
    else
        say "adding worktree $WT at $HASH"
        force=()
        # After e.g. `cargo clean` the directory is gone but git still lists it: override that.
        if git -C "$ROOT" worktree list --porcelain | grep -qxF "worktree $WT"; then force=(--force); fi
        git -C "$ROOT" worktree add "${force[@]}" --detach "$WT" "$HASH" >&2 ||
            die "git worktree add failed"
    fi
    OLD_BIN=$WT/target/release/bumpbake
    if [[ -x $OLD_BIN ]]; then
        say "reusing baseline build $OLD_BIN"
    else
        say "building baseline $SHORT (release) in $WT"
        (cd "$WT" && CARGO_TARGET_DIR=$WT/target $CARGO build --release --bin bumpbake >&2) ||
            die "the baseline $BASE_REV does not build"
        [[ -x $OLD_BIN ]] || die "$OLD_BIN missing after the build"
    fi
fi
if [[ -z ${NEW_BIN:-} ]]; then
    say "building the current tree (release)"
    (cd "$ROOT" && $CARGO build --release --bin bumpbake >&2) ||
        die "the current tree does not build"
    NEW_BIN=${CARGO_TARGET_DIR:-$ROOT/target}/release/bumpbake
    [[ $NEW_BIN == /* ]] || NEW_BIN=$ROOT/$NEW_BIN
    [[ -x $NEW_BIN ]] || die "$NEW_BIN missing after the build"
fi

# Private copies of both binaries in the (emptied) run directory: a rebuild of target/release in
# the middle of the run (the restructuring goes on) cannot mix two builds into one side.
# Both copies are named bumpbake, so messages that print the program name agree too.
mkdir -p "$RUN/bin/old" "$RUN/bin/new"
cp "$OLD_BIN" "$RUN/bin/old/bumpbake"
cp "$NEW_BIN" "$RUN/bin/new/bumpbake"
say "old: $OLD_BIN (sha256 $(sha256sum <"$RUN/bin/old/bumpbake" | cut -c1-12))"
say "new: $NEW_BIN (sha256 $(sha256sum <"$RUN/bin/new/bumpbake" | cut -c1-12))"

# ---------------------------------------------------------------------------------------------
# 2. The command list. Each entry: a unique name (its output directory), the expected exit code,
#    a kind (out: exit code + files + stdout; json: exit code + files; err: exit code only), and
#    the arguments (no whitespace inside one argument). Paths are relative to the command's own
#    directory: ../fixtures/... or ../<earlier command>/<file>. Order matters: inputs first.
# ---------------------------------------------------------------------------------------------
NAMES=()
EXPECT=()
KINDS=()
ARGV=()
add() { # add RC KIND NAME ARGS...
    local rc=$1 kind=$2 name=$3 a
    shift 3
    for a in "$@"; do [[ $a != *[[:space:]]* && -n $a ]] || die "bad argument '$a' in $name"; done
    for a in "${NAMES[@]}"; do [[ $a != "$name" ]] || die "duplicate command name $name"; done
    [[ $name =~ ^[A-Za-z0-9._-]+$ && $name != fixtures ]] || die "bad command name $name"
    if [[ $kind == out && " $* " == *" --json "* ]]; then kind=json; fi
    NAMES+=("$name")
    EXPECT+=("$rc")
    KINDS+=("$kind")
    ARGV+=("$*")
}
run() { add 0 out "$@"; }        # run NAME ARGS...: must succeed
run_rc() { add "$1" out "${@:2}"; } # run_rc RC NAME ARGS...: a run with a defined non-zero exit
err() { add "$1" err "${@:2}"; }  # err RC NAME ARGS...: an error case, exit code only

S=../fixtures/sine-16bit.png     # 256 x 256, 16-bit grey, tileable
G=../fixtures/gaussian-8bit.png  # 128 x 128, 8-bit grey
E=../h2n-sine-s8-exr/n.exr       # float normals written by height2normal (encode's input)

# --- height2normal: every filter, edge mode, convention, option and output format
run h2n-sine height2normal $S -o n.png
run h2n-sine-s8-exr height2normal $S -o n.exr --strength 8
for f in forward central sobel prewitt scharr central4 central6 farid5 auto; do
    run h2n-sine-$f height2normal $S -o n.png --strength 8 --filter $f
done
for f in forward sobel central4 farid5 auto; do
    run h2n-gauss-$f height2normal $G -o n.png --strength 32 --edge clamp --filter $f
done
for e in wrap clamp mirror; do
    run h2n-gauss-edge-$e height2normal $G -o n.png --strength 32 --filter central --edge $e
    run h2n-sine-edge-$e height2normal $S -o n.png --strength 8 --filter central6 --edge $e
done
run h2n-directx height2normal $S -o n.png --strength 8 --convention directx
run h2n-invert-x height2normal $S -o n.png --strength 8 --invert-x
run h2n-depth height2normal $G -o n.png --strength 16 --depth
run h2n-density height2normal $S -o n.png --strength 4 --density 2.5
run h2n-density-gauss height2normal $G -o n.png --strength 16 --density 2.5 --edge mirror --filter scharr
run h2n-world height2normal $S -o n.png --world-height 0.05 --world-width 2
run h2n-world-gauss height2normal $G -o n.exr --world-height 0.5 --world-width 4 --edge mirror
run h2n-bits16-png height2normal $S -o n.png --strength 8 --bits 16
run h2n-bits16-tif height2normal $G -o n.tif --strength 32 --bits 16
run h2n-tif8 height2normal $S -o n.tif --strength 8
run h2n-rg height2normal $S -o n.png --strength 8 --channels rg
run h2n-rg-exr height2normal $S -o n.exr --strength 8 --channels rg
run h2n-rg16-tif height2normal $G -o n.tif --strength 32 --channels rg --bits 16
run h2n-png-balanced height2normal $S -o n.png --strength 8 --png-compression balanced
run h2n-png-high height2normal $G -o n.png --strength 32 --png-compression high
run h2n-threads1 height2normal $S -o n.png --strength 8 --filter sobel --threads 1
run h2n-threads2 height2normal $S -o n.png --strength 8 --filter sobel --threads 2
run h2n-json height2normal $G -o n.exr --json

# --- procedural: every pattern, several options, height outputs as PNG and EXR
run pr-bumps procedural bumps -o n.png --size 96x64 --height-out h.png
run pr-bumps-ss procedural bumps -o n.png --size 128 --supersample 2 --density 4 --bump-size 0.2
run pr-bumps-json procedural bumps -o n.exr --size 64 --height-out h.exr --json
run pr-sine procedural sine -o n.png --size 128 --fx 3 --fy 2 --height-out h.exr
run pr-sine-dx16 procedural sine -o n.png --size 96x64 --strength 2 --convention directx --bits 16
run pr-domes procedural domes -o n.png --size 128 --supersample 2 --height-out h.png
run pr-domes-tif procedural domes -o n.tif --size 96x64 --density 3 --radius 0.3 --strength 4
run pr-dimples procedural dimples -o n.png --size 96x64 --channels rg --height-out h.exr
run pr-dimples-ss procedural dimples -o n.png --size 128 --supersample 2 --sphere-radius 0.6
run pr-bricks procedural bricks -o n.png --size 128 --supersample 2 --height-out h.png
run pr-bricks-opts procedural bricks -o n.tif --size 128x64 --rows 6 --columns 3 --mortar 0.05 --bevel 0.1 --strength 3 --bits 16
run pr-noise procedural noise -o n.png --size 128 --seed 7 --height-out h.exr
run pr-noise-opts procedural noise -o n.png --size 96 --seed 1 --frequency 4 --octaves 3 --gain 0.6 --supersample 2 --height-out h.png --json

# --- height2normal on the procedural outputs: float and 16-bit heights, colour channels
run h2n-from-exr-height height2normal ../pr-noise/h.exr -o n.png --strength 4
run h2n-from-png16-height height2normal ../pr-bricks/h.png -o n.png --filter scharr
run h2n-channel-luma height2normal ../pr-sine/n.png -o n.png
run h2n-channel-r height2normal ../pr-sine/n.png -o n.png --channel r
run h2n-channel-avg height2normal ../pr-sine/n.png -o n.png --channel avg
run h2n-channel-g-16bit height2normal ../pr-sine-dx16/n.png -o n.png --channel g --filter central

# --- encode (float normals made above to colours)
run enc-round encode $E -o n.png
run enc-best-fit encode $E -o n.png --quantize best-fit
run enc-best-fit16 encode $E -o n.png --quantize best-fit --bits 16
run enc-bits16 encode $E -o n.tif --bits 16
run enc-directx encode $E -o n.png --convention directx
run enc-rg encode $E -o n.png --channels rg
run enc-renorm encode $E -o n.png --renormalize
run enc-from-rg-exr encode ../h2n-rg-exr/n.exr -o n.png
run enc-procedural-json encode ../pr-bumps-json/n.exr -o n.tif --json

# --- decode (colours made above to float normals)
run dec-png decode ../h2n-sine/n.png -o n.exr
run dec-rg decode ../h2n-rg/n.png -o n.exr --reconstruct-z
run dec-directx decode ../h2n-directx/n.png -o n.exr --convention directx
run dec-tif16 decode ../h2n-bits16-tif/n.tif -o n.exr
run dec-exr-rg decode ../h2n-rg-exr/n.exr -o n.exr
run dec-json decode ../enc-best-fit/n.png -o n.exr --json

# --- convert
run cv-dx-to-gl convert ../h2n-directx/n.png -o n.png --from directx --to opengl
run cv-invert-x convert ../h2n-sine/n.png -o n.png --invert-x
run cv-renorm convert ../enc-best-fit/n.png -o n.png --renormalize
run cv-bits16 convert ../h2n-sine/n.png -o n.tif --bits 16
run cv-16-to-8 convert ../h2n-bits16-png/n.png -o n.png --bits 8
run cv-rg-to-rgb convert ../h2n-rg/n.png -o n.png --reconstruct-z --channels rgb
run cv-to-rg-directx convert ../h2n-sine/n.png -o n.png --channels rg --to directx
run cv-from-exr convert $E -o n.png
run cv-best-fit convert ../h2n-sine/n.png -o n.png --quantize best-fit
run cv-json convert ../dec-png/n.exr -o n.tif --bits 16 --json

# --- check: the text report is compared; --strict exit codes
run chk-png check ../h2n-sine/n.png
run chk-exr check $E
run chk-rg check ../h2n-rg/n.png --reconstruct-z
run chk-rg-raw check ../h2n-rg/n.png
run chk-tif16 check ../h2n-bits16-tif/n.tif
run chk-best-fit check ../enc-best-fit/n.png
run chk-strict-pass check ../enc-round/n.png --strict
run_rc 1 chk-strict-fail check ../enc-best-fit/n.png --strict
run chk-strict-list check ../enc-best-fit/n.png --strict=degenerate,below-surface
run_rc 1 chk-strict-rg check ../h2n-rg/n.png --strict=below-surface
run chk-tolerance check ../enc-best-fit/n.png --unit-tolerance 1 --strict
run chk-json check ../h2n-directx/n.png --json
run_rc 1 chk-strict-json check ../enc-best-fit/n.png --strict --json

# --- preview: every method, sphere, shadows, supersampling, sheet and error map (small sizes)
for m in none parallax offset-limited steep pom relief exact; do
    run pv-$m preview --height $S -o p.png --size 96 --method $m
done
run pv-sphere preview --height ../pr-domes/h.png -o p.png --size 96 --shape sphere --method relief --shadows
run pv-sphere-spp preview --height $S -o p.png --size 64 --shape sphere --spp 2 --view-angle 30
run pv-textures preview --height ../pr-bricks/h.png --normal ../pr-bricks/n.png --color ../pr-noise/n.png -o p.png --size 96x64 --view-angle 60 --spp 2
run pv-exact-shadows preview --height $G -o p.png --size 64 --method exact --shadows --light-point 0.5,0.5,2 --depth
run pv-steep-opts preview --height $S -o p.png --size 96 --method steep --samples 12 --scale 0.08 --bias 0.01 --tiles 2 --fov 60 --view-azimuth 200 --light-angle 30 --light-azimuth 90 --ambient 0.2 --specular 0.5 --shininess 16
run pv-relief-opts preview --height $G -o p.png --size 96 --method relief --refine 3 --samples-min 4 --samples-max 16 --filter sobel --strength 4 --edge clamp
run pv-directx preview --height $S --normal ../h2n-directx/n.png --convention directx -o p.png --size 96 --method pom --shadows
run pv-sheet preview --height $S -o p.png --size 96 --sheet s.png --cell 48 --error-out e.png
run pv-sheet-opts preview --height ../pr-noise/h.exr -o p.png --size 64 --sheet s.png --cell 48 --sheet-angles 0,60 --sheet-methods pom,relief,exact --spp 2
run pv-error-json preview --height $S -o p.png --size 96 --method parallax --view-angle 70 --error-out e.png --json

# --- error cases: exit codes only
err 1 err-missing-input height2normal ../fixtures/does-not-exist.png -o n.png
err 1 err-bad-extension height2normal $S -o n.bmp
err 1 err-encode-to-exr encode $E -o n.exr
err 2 err-usage-no-output height2normal $S
err 2 err-unknown-strict check ../h2n-sine/n.png --strict=bogus
err 2 err-strength-conflict height2normal $S -o n.png --strength 2 --world-height 1 --world-width 1

# ---------------------------------------------------------------------------------------------
# 3. Run every command with each binary
# ---------------------------------------------------------------------------------------------
N=${#NAMES[@]}
for side in old new; do
    dir=$RUN/$side
    mkdir -p "$dir/fixtures" "$dir/.meta"
    cp "$ROOT"/fixtures/*.png "$dir/fixtures/"
    say "running $N commands with the $side binary"
    for ((i = 0; i < N; i++)); do
        name=${NAMES[i]}
        read -r -a args <<<"${ARGV[i]}"
        mkdir "$dir/$name"
        rc=0
        (cd "$dir/$name" && exec timeout "$CMD_TIMEOUT" "$RUN/bin/$side/bumpbake" "${args[@]}") \
            </dev/null >"$dir/.meta/$name.out" 2>"$dir/.meta/$name.err" || rc=$?
        echo "$rc" >"$dir/.meta/$name.rc"
        if [[ ${KINDS[i]} == json ]] && command -v python3 >/dev/null; then
            python3 - "$dir/.meta/$name.out" >"$dir/.meta/$name.stdout.stripped.json" 2>/dev/null <<'PY' || true
import json, sys
VOLATILE = {"time_ms", "peak_rss_mib", "render_ms"}
def strip(v):
    if isinstance(v, dict):
        return {k: strip(x) for k, x in v.items() if k not in VOLATILE}
    if isinstance(v, list):
        return [strip(x) for x in v]
    return v
for line in open(sys.argv[1]):
    if line.strip():
        print(json.dumps(strip(json.loads(line)), sort_keys=True))
PY
        fi
    done
done

# ---------------------------------------------------------------------------------------------
# 4. Compare
# ---------------------------------------------------------------------------------------------
files_of() { (cd "$1" && find . -type f | sed 's|^\./||' | LC_ALL=C sort); }

FILES=0
STDOUTS=0
STDERR_DIFF=()
FAILED=()
BADTEST=()
for ((i = 0; i < N; i++)); do
    name=${NAMES[i]}
    kind=${KINDS[i]}
    o=$RUN/old/$name
    n=$RUN/new/$name
    rc_old=$(<"$RUN/old/.meta/$name.rc")
    rc_new=$(<"$RUN/new/.meta/$name.rc")
    what=()
    notes=()
    if [[ $rc_old != "${EXPECT[i]}" ]]; then
        BADTEST+=("$name")
        what+=("baseline exit $rc_old, the list expects ${EXPECT[i]}: fix the command ($(head -c 200 "$RUN/old/.meta/$name.err" | tr '\n' ' '))")
    fi
    [[ $rc_old == "$rc_new" ]] || what+=("exit code old $rc_old new $rc_new")
    nfiles=0
    if [[ $kind != err ]]; then
        only_old=$(comm -23 <(files_of "$o") <(files_of "$n") | tr '\n' ' ')
        only_new=$(comm -13 <(files_of "$o") <(files_of "$n") | tr '\n' ' ')
        [[ -z $only_old ]] || what+=("only old wrote: ${only_old% }")
        [[ -z $only_new ]] || what+=("only new wrote: ${only_new% }")
        differ=()
        while IFS= read -r f; do
            [[ -n $f ]] || continue
            nfiles=$((nfiles + 1))
            cmp -s "$o/$f" "$n/$f" || differ+=("$f ($(stat -c %s "$o/$f") vs $(stat -c %s "$n/$f") bytes)")
        done < <(comm -12 <(files_of "$o") <(files_of "$n"))
        FILES=$((FILES + nfiles))
        [[ ${#differ[@]} -eq 0 ]] || what+=("files differ: ${differ[*]}")
        if [[ $kind == out ]]; then
            STDOUTS=$((STDOUTS + 1))
            if ! cmp -s "$RUN/old/.meta/$name.out" "$RUN/new/.meta/$name.out"; then
                what+=("stdout differs")
                notes+=("$({ diff "$RUN/old/.meta/$name.out" "$RUN/new/.meta/$name.out" || true; } | head -n 8 | sed 's/^/      /')")
            fi
        fi
    fi
    cmp -s "$RUN/old/.meta/$name.err" "$RUN/new/.meta/$name.err" || STDERR_DIFF+=("$name")
    label="$(printf '%3d' $((i + 1))) $name"
    if [[ ${#what[@]} -eq 0 ]]; then
        case $kind in
        err) echo "PASS $label (exit $rc_old)" ;;
        json) echo "PASS $label (exit $rc_old, $nfiles file(s); JSON stdout not compared)" ;;
        *) echo "PASS $label (exit $rc_old, $nfiles file(s), stdout)" ;;
        esac
    else
        FAILED+=("$name")
        old_ifs=$IFS
        IFS=';'
        echo "DIFF $label: ${what[*]}"
        IFS=$old_ifs
        for note in "${notes[@]}"; do [[ -z $note ]] || echo "$note"; done
    fi
done

echo
elapsed=$((SECONDS - START))
# For information only (messages may be reworded; not part of the byte-identity contract).
[[ ${#STDERR_DIFF[@]} -eq 0 ]] ||
    echo "note: stderr (not compared) differs for ${#STDERR_DIFF[@]} command(s): ${STDERR_DIFF[*]}"
if [[ ${#FAILED[@]} -eq 0 ]]; then
    echo "$N commands, $FILES output files compared, all byte-identical"
    echo "(also equal: $N exit codes, $STDOUTS text stdouts; ${elapsed}s; outputs in $RUN)"
    exit 0
fi
echo "FAILED: ${#FAILED[@]} of $N commands differ ($FILES output files compared; ${elapsed}s): ${FAILED[*]}"
[[ ${#BADTEST[@]} -eq 0 ]] ||
    echo "  of which ${#BADTEST[@]} do not give the expected exit code with the baseline (a broken command list): ${BADTEST[*]}"
echo "  outputs, stdout and stderr in $RUN/{old,new}"
exit 1
