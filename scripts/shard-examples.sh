#!/usr/bin/env bash
# The two ways the README distributes a batch, run here and checked against one unsharded run.
#
#   scripts/shard-examples.sh          (`make shards`; not part of `make test`)
#
# 1. A small library, made with bumpbake itself: 40 noise height maps of 64 x 64 (16-bit) in
#    nested folders (heights/, heights/rock/, heights/rock/granite/, heights/wood/), and a
#    manifest bake.toml of three jobs: height2normal of heights/**/*_h.png to
#    baked/{dir}/{stem}_n.png; the same with other options (sobel, strength 4, 16-bit TIFF) to
#    baked/tiff/{dir}/{stem}_n.tif; and a procedural job with two outputs (a normal and a height
#    map). That is the "checkout": the sources every run starts from.
# 2. A: one unsharded `bumpbake batch bake.toml` in a copy of the checkout.
# 3. B, the CI matrix: for K = 1..4, a fresh copy of the checkout (one per CI machine) runs
#    `bumpbake batch bake.toml --shard K/4 --report report-K.json`, one after the other; then the
#    four baked/ trees are merged into one (as downloading the four artifacts does), checking that
#    no file comes in two artifacts.
# 4. C, xargs: one copy of the checkout, `seq 1 4 | xargs -P 4 -I{} bumpbake batch bake.toml
#    --shard {}/4 --quiet --report report-{}.json`, the four shards at once in one folder.
#    Then an unsharded `batch` in C must skip every task (the shards' state files are read).
# Checks: B's and C's sets of outputs equal A's and every output is byte-identical to A's (cmp);
# every task of each report is "done"; the "done" outputs of the four shards' reports are
# disjoint and together are A's; the shards' task counts add up to the plan; nothing is written
# outside baked/ but the state files and the reports. Prints one PASS line, or each difference
# and FAIL (exit 1).
#
# Environment: BUMPBAKE=path (default target/release/bumpbake, built with cargo if missing);
# KEEP=1 keeps the work folder (printed) instead of removing it. Needs bash, coreutils, cmp,
# xargs, python3 (JSON).
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$PWD

if [[ -n ${BUMPBAKE:-} ]]; then
  bin=$(realpath "$BUMPBAKE")
else
  bin=$repo/target/release/bumpbake
  [[ -x $bin ]] || cargo build --release --quiet
fi
[[ -x $bin ]] || { echo "shard-examples: no binary at $bin" >&2; exit 2; }

work=$(mktemp -d "${TMPDIR:-/tmp}/shard-examples.XXXXXX")
if [[ ${KEEP:-0} == 1 ]]; then
  echo "shard-examples: work folder kept: $work" >&2
else
  trap 'rm -rf "$work"' EXIT
fi
cd "$work"

shards=4
problems=0
problem() {
  echo "shard-examples: $*" >&2
  problems=$((problems + 1))
}

# --- 1. The checkout.
mkdir -p src/heights/rock/granite src/heights/wood src/gen
folders=(heights heights/rock heights/rock/granite heights/wood)
for ((i = 0; i < 40; i++)); do
  echo "$i ${folders[i % 4]}"
done | xargs -P "$(nproc)" -n 2 sh -c \
  '"$0" procedural noise --size 64 --seed "$1" -o "src/gen/n$1.png" --height-out "src/$2/m$1_h.png" >/dev/null' "$bin"
rm -rf src/gen
cat >src/bake.toml <<'EOF'
[[job]]
command = "height2normal"
inputs = "heights/**/*_h.png"
output = "baked/{dir}/{stem}_n.png"

[[job]]
command = "height2normal"
inputs = "heights/**/*_h.png"
output = "baked/tiff/{dir}/{stem}_n.tif"
filter = "sobel"
strength = 4.0
bits = 16

[[job]]
command = "procedural"
pattern = "bricks"
output = "baked/bricks_n.png"
height-out = "baked/bricks_h.png"
size = "128"
EOF
(cd src && find . -type f | sort) >sources.txt

# Files of a tree, relative to it, sorted.
tree() { (cd "$1" && find . -type f | sort); }

# --- 2. A: unsharded.
cp -r src A
(cd A && "$bin" batch bake.toml --quiet --report report.json)

# --- 3. B: the matrix, one fresh checkout per shard, then the artifacts merged.
mkdir B
for ((k = 1; k <= shards; k++)); do
  cp -r src "B$k"
  (cd "B$k" && "$bin" batch bake.toml --shard "$k/$shards" --report "report-$k.json" --quiet)
  if [[ -d B$k/baked ]]; then
    while IFS= read -r f; do
      if [[ -e B/$f ]]; then
        problem "B: $f is in two artifacts (shard $k and an earlier one)"
      else
        mkdir -p "$(dirname "B/$f")"
        cp "B$k/baked/$f" "B/$f"
      fi
    done < <(tree "B$k/baked")
  fi
done

# --- 4. C: xargs -P, one folder.
cp -r src C
(cd C && seq 1 "$shards" | xargs -P "$shards" -I{} "$bin" batch bake.toml --shard "{}/$shards" \
  --quiet --report "report-{}.json")

# --- Checks.
# Outputs: B's merged tree and C's baked/ against A's baked/.
tree A/baked >a.txt
for copy in B C; do
  dir=$copy
  [[ $copy == C ]] && dir=C/baked
  tree "$dir" >"$copy.txt"
  if ! diff -q a.txt "$copy.txt" >/dev/null; then
    problem "$copy: its set of outputs differs from A's:"
    diff a.txt "$copy.txt" | sed 's/^/  /' >&2 || true
  fi
  while IFS= read -r f; do
    if [[ -f $dir/$f ]] && ! cmp -s "A/baked/$f" "$dir/$f"; then
      problem "$copy: $f differs from A's"
    fi
  done <a.txt
done
# Nothing but baked/, the state files and the reports is written beside the sources.
for dir in A B1 B2 B3 B4 C; do
  while IFS= read -r f; do
    case $f in
      ./baked/* | ./report*.json | ./.bumpbake-state.json | ./.bumpbake-state.shard-*-of-"$shards".json) ;;
      *) problem "$dir: unexpected file $f" ;;
    esac
  done < <(comm -13 sources.txt <(tree "$dir"))
done
# The unsharded rerun in C skips everything the shards made.
(cd C && "$bin" batch bake.toml --quiet --report rerun.json)

python3 - "$shards" >summary.txt <<'EOF' || problems=$((problems + 1))
import json, sys

shards = int(sys.argv[1])
bad = []

def load(path):
    with open(path) as f:
        return json.load(f)

def done_outputs(report, where):
    outs = []
    for f in report["files"]:
        if f["status"] != "done":
            bad.append(f"{where}: {f['origin']} is {f['status']}: {f.get('error', f.get('reason', ''))}")
        outs += f["outputs"]
    return outs

a = load("A/report.json")
a_outs = done_outputs(a, "A")
plan = a["summary"]["tasks_in_plan"]
if len(a_outs) != len(set(a_outs)):
    bad.append("A: an output is reported twice")
counts = {}
for copy, paths in (("B", [f"B{k}/report-{k}.json" for k in range(1, shards + 1)]),
                    ("C", [f"C/report-{k}.json" for k in range(1, shards + 1)])):
    seen = {}
    per = []
    for k, path in enumerate(paths, 1):
        r = load(path)
        if r["shard"] != f"{k}/{shards}":
            bad.append(f"{path}: shard is {r['shard']}, expected {k}/{shards}")
        if r["summary"]["tasks_in_plan"] != plan:
            bad.append(f"{path}: tasks_in_plan {r['summary']['tasks_in_plan']}, A's plan has {plan}")
        outs = done_outputs(r, path)
        per.append(r["summary"]["total"])
        for o in outs:
            if o in seen:
                bad.append(f"{copy}: {o} written by shard {seen[o]} and shard {k}")
            seen[o] = k
    if sum(per) != plan:
        bad.append(f"{copy}: the shards ran {sum(per)} tasks, the plan has {plan}")
    if set(seen) != set(a_outs):
        bad.append(f"{copy}: the shards' done outputs are not A's: "
                   f"missing {sorted(set(a_outs) - set(seen))}, extra {sorted(set(seen) - set(a_outs))}")
    counts[copy] = per
rerun = load("C/rerun.json")["summary"]
if rerun["skipped"] != plan or rerun["done"] != 0:
    bad.append(f"C: the unsharded rerun after the shards ran {rerun['done']} and skipped "
               f"{rerun['skipped']} of {plan} tasks (expected: all skipped)")
for b in bad:
    print(f"shard-examples: {b}", file=sys.stderr)
if bad:
    sys.exit(1)
print(f"{plan} tasks ({len(a_outs)} outputs), tasks per shard {'+'.join(map(str, counts['B']))}; "
      f"matrix (4 checkouts, merged) and xargs -P {shards} (one folder) each equal the unsharded run "
      f"file for file and byte for byte, no output written by two shards, unsharded rerun skipped all {plan}")
EOF

if ((problems)); then
  echo "shard-examples: FAIL ($problems problem(s))"
  exit 1
fi
echo "shard-examples: PASS: $(cat summary.txt)"
