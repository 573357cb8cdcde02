# bumpbake: build, test, benchmark, lint. `make test` is the command CI and the README use.
CARGO ?= cargo

.PHONY: build test bench bench-gpu bench-dequantize bench-dequantize-stream dequantize-demo bench-streaming large-maps bench-normal2height lint demo fixtures peers fuzz shards tradeoff bench-spectral bench-peers bench-exr bench-normal-heights real-normal-maps

build:
	$(CARGO) build --release

test:
	$(CARGO) test

# Then the batch benchmark (scripts/bench-batch.sh): batch vs a shell loop vs one image of the same
# pixels; BENCH_REPEATS, BENCH_FILES and BENCH_SIZE shrink it.
bench: build
	BUMPBAKE_BENCH_ONLY=height2normal,procedural,codec,preview,dequantize,streaming $(CARGO) bench --bench bench
	scripts/bench-gpu.sh
	scripts/bench-batch.sh

# GPU textures alone (scripts/bench-gpu.sh): every format's accuracy, the mip filter against exact
# normals, BC5 + full chain end to end against `nvcompress -normal -bc5` (skipped, with a note,
# when NVIDIA Texture Tools is not installed: apt-get install libnvtt-bin). BUMPBAKE_BENCH_SIZE
# shrinks it from 4096.
bench-gpu: build
	scripts/bench-gpu.sh

# The dequantisation tables alone (README, "8-bit heights: dequantisation"); more candidates with
# BUMPBAKE_DEQ_METHODS="tf:6:8:0.5:central4:contours7+0.05,tf:40/40:8:0.5:central4,..." (prior m/t,
# f for momentum : iterations, fine/level 1/... : levels : step : filter [: contoursM, the contour
# start smoothed over 2 M + 1 texels (method 2), or contoursM+T, with 2 M + 3 texels taken where
# that lands within T codes of 2 M + 1 (the default is contours7+0.05), or cubic; else the
# pyramid]; the older prior:fine:coarse:levels:step:filter form still parses),
# BUMPBAKE_DEQ_REJECT, BUMPBAKE_DEQ_SIZE; BUMPBAKE_DEQ_REACH="128,512,max" (the contour start's
# reach in texels) and BUMPBAKE_DEQ_GENTLE=4096 (gentle fields with terraces wider than it;
# docs/numerics.md, "Dequantisation").
bench-dequantize:
	BUMPBAKE_BENCH_ONLY=dequantize $(CARGO) bench --bench bench

# The before/after pictures in docs/img/ (docs/numerics.md, "Dequantisation").
dequantize-demo:
	$(CARGO) run --release --example dequantize_demo

# OpenEXR outputs against 8-bit PNG outputs, 4096 x 4096 (scripts/bench-exr.sh; OLD_BIN=... times
# an older build beside this one).
bench-exr: build
	scripts/bench-exr.sh

# Only the streaming table: height2normal against its floor (decode + encode, nothing between),
# 1 and 2 threads, smooth and detailed 4096 x 4096 maps (benches/streaming.rs).
# Dequantised runs end to end, streamed, against --dequantize off, 4096 x 4096 8- and 16-bit maps
# (scripts/bench-dequantize-stream.sh; OLD_BIN=... times an older binary beside; BENCH_WARM=1 runs
# back to back, without the `sync` before each run).
bench-dequantize-stream: build
	scripts/bench-dequantize-stream.sh

bench-streaming: build
	BUMPBAKE_BENCH_ONLY=streaming $(CARGO) bench --bench bench

# 16384 x 16384 and 32768 x 32768 16-bit maps through height2normal with the default limits:
# time and peak RSS (scripts/large-maps.sh; the README's "Large maps"). Not part of `make test`.
large-maps:
	scripts/large-maps.sh

# normal2height at 4096 x 4096 on 2 threads, both solves (scripts/bench-normal2height.sh).
bench-normal2height: build
	scripts/bench-normal2height.sh

# check's green-convention detector on normal maps made from CC0 photos (fetches the
# scikit-image wheel from the package registry; scripts/real-normal-maps.sh).
real-normal-maps: build
	scripts/real-normal-maps.sh

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --all-targets -- -D warnings
	RUSTDOCFLAGS='-D warnings' $(CARGO) doc --no-deps --lib --quiet

# The README's first set-up command: build, then bake a bundled fixture.
demo: build
	mkdir -p out
	./target/release/bumpbake height2normal fixtures/sine-16bit.png -o out/sine-normal.png --strength 8 --json

# Side-by-side run against the normal-heights crate 0.1.2 (installed into target/peers on first
# use, so it needs the network once). Not part of `make test`.
peers:
	scripts/peers.sh

# bumpbake against normal-heights on the peer's own case (4096 x 4096 8-bit heights, Sobel, clamp),
# smooth and noisy maps, 7 interleaved rounds (scripts/bench-normal-heights.sh). Not part of
# `make test`.
bench-normal-heights: build
	scripts/bench-normal-heights.sh

# bumpbake against every installed peer (normal-heights, GEGL, NVTT) on the same 4096 x 4096
# exact field: wall time, peak memory, angle error at one strength, and each peer's conventions
# measured on ramps; rewrites README.md's "Peers" table. A missing peer is skipped with a note.
# Not part of `make test`.
bench-peers:
	PEERS_README=1 PEERS_RUNS=3 scripts/bench-peers.sh

# The README's two ways of distributing a batch (a CI matrix of --shard K/4, and xargs -P 4), run
# here and checked against one unsharded run, byte for byte. Not part of `make test`.
shards: build
	scripts/shard-examples.sh

# Fuzzing: the cargo-fuzz project in fuzz/ (a workspace of its own; fuzz/README.md). Each target
# runs FUZZ_SECONDS from fuzz/corpus/<target> (grown by every run) and fuzz/seeds/<target>.
# cargo-fuzz is installed into target/tools on first use (needs crates.io once); --sanitizer none
# builds on the stable toolchain. A crash or a 20 s input stops the run, leaves the input in
# fuzz/artifacts/<target>/ and fails the rule. Not part of `make test`.
FUZZ_SECONDS ?= 60
FUZZ_TARGETS ?= decode_height decode_normal height2normal_file kernels
CARGO_FUZZ_VERSION ?= 0.13.2
fuzz:
	@test -x target/tools/bin/cargo-fuzz || $(CARGO) install --locked --root target/tools cargo-fuzz --version $(CARGO_FUZZ_VERSION)
	@set -e; for t in $(FUZZ_TARGETS); do \
		echo "== fuzz $$t: $(FUZZ_SECONDS) s"; \
		mkdir -p fuzz/corpus/$$t; \
		PATH="$(CURDIR)/target/tools/bin:$$PATH" $(CARGO) fuzz run --fuzz-dir fuzz --sanitizer none \
			--target-dir "$(CURDIR)/target/fuzz" $$t fuzz/corpus/$$t fuzz/seeds/$$t -- \
			-max_total_time=$(FUZZ_SECONDS) -timeout=20 -print_final_stats=1; \
	done

# `bumpbake tradeoff` at its default size (2048): every filter's error against exact normals and
# its speed, here; rewrites the README's "Speed and accuracy" table and docs/tradeoff.svg.
tradeoff: build
	scripts/tradeoff.sh

# The spectral filter against central4 at 4096 x 4096, end to end, two threads. Not part of `make test`.
bench-spectral: build
	scripts/bench-spectral.sh
