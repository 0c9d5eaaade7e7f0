# The two commands of the README:
#   make demo   - the main job
#   make test   - everything CI checks (formatting, lints, all tests with their oracles, the Python
#                 package's pytest tests); lock-step, deterministic, passes on a busy machine
#   make test-realtime - the wall-clock runs (jitter, deadline misses, UDP walks in real time):
#                 an idle machine and permission for SCHED_FIFO (root or CAP_SYS_NICE)
# Both first run scripts/setup.sh, which installs what a fresh Debian machine lacks (idempotent).

CARGO ?= cargo

.PHONY: setup demo test test-python test-realtime build bench fmt clean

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
	$(MAKE) test-python

# The Python package (python/: PyO3 + maturin, abi3) built and installed into target/venv, then its
# pytest tests against the CLI that `cargo test` has just built (target/debug/amber). The wheel is
# built with the dev profile (MATURIN_PEP517_ARGS), reusing `cargo test`'s build of the libraries
# (Cargo.toml optimizes the package's own crate); `pip install ./python` alone builds a release wheel. maturin,
# pytest, ray (the campaign test's local cluster), matplotlib (the examples) and the log test's
# readers (mcap, mcap-protobuf-support, foxglove-schemas-protobuf, jsonschema) are installed when
# missing. The venv's bin on PATH: maturin's build hook runs the `maturin` command.
PY = target/venv/bin/python
test-python: setup
	@$(PY) -c "import maturin, pytest, ray, matplotlib, mcap, mcap_protobuf, foxglove_schemas_protobuf, jsonschema" 2>/dev/null || \
	  $(PY) -m pip install -q --disable-pip-version-check "maturin>=1.5,<2" pytest ray matplotlib \
	    mcap mcap-protobuf-support foxglove-schemas-protobuf jsonschema
	PATH="$(CURDIR)/target/venv/bin:$$PATH" MATURIN_PEP517_ARGS="--profile dev" $(PY) -m pip install -q --disable-pip-version-check --no-build-isolation --no-deps ./python
	@test -x target/debug/amber || $(CARGO) build -p amber
	AMBER_BIN=$(CURDIR)/target/debug/amber $(PY) -m pytest -q python/tests

# The real-time tests are #[ignore]d in the default suite; one at a time (they must not share the cores),
# built with --release (the default suite's tests are built at opt-level 1: not what a robot runs).
# Their figures depend on the machine's load (printed first) and, on a virtual machine, on the host's
# (each run prints its steal time); --nocapture: the figures of the runs that pass are printed too;
# scripts/sched-trace.sh records the scheduler's trace of a run.
test-realtime: setup
	@echo "test-realtime: $$(uptime)"
	$(CARGO) test --release -p hw-driver --test driver --test net_loopback --test mcap_log -- --ignored --test-threads=1 --nocapture
	$(CARGO) test --release -p mpc-runtime --test solver -- --ignored --test-threads=1 --nocapture
	$(CARGO) test --release -p amber --test robotd -- --ignored --test-threads=1 --nocapture

bench: build
	./target/release/amber bench model
	./target/release/amber bench mpc

fmt:
	$(CARGO) fmt --all
