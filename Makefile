# bumpbake: build, test, benchmark, lint. `make test` is the command CI and the README use.
CARGO ?= cargo

.PHONY: build test bench lint demo fixtures peers

build:
	$(CARGO) build --release

test:
	$(CARGO) test

bench:
	$(CARGO) bench --bench bench

lint:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --all-targets -- -D warnings

# The README's first set-up command: build, then bake a bundled fixture.
demo: build
	mkdir -p out
	./target/release/bumpbake height2normal fixtures/sine-16bit.png -o out/sine-normal.png --strength 8 --json

# Side-by-side run against the normal-heights crate 0.1.2 (installed into target/peers on first
# use, so it needs the network once). Not part of `make test`.
peers:
	scripts/peers.sh
