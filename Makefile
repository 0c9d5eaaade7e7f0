# The two commands of the README:
#   make demo   - the main job
#   make test   - everything CI checks (formatting, lints, all tests with their oracles)
# Both first run scripts/setup.sh, which installs what a fresh Debian machine lacks (idempotent).

CARGO ?= cargo

.PHONY: setup demo test build bench fmt clean

setup:
	@scripts/setup.sh

build: setup
	$(CARGO) build --release

demo: build
	./target/release/amber demo

test: setup
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings
	$(CARGO) test --workspace

bench: build
	./target/release/amber bench model
	./target/release/amber bench mpc

fmt:
	$(CARGO) fmt --all
