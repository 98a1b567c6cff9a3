# The two commands a fresh machine needs: `make bench` (the main job) and `make test`
# (everything CI checks). Both install what they need by themselves.

CARGO ?= cargo
EMBEDDED_TARGET := thumbv7em-none-eabihf
NO_STD_CRATES := -p adaptigrip-core -p adaptigrip-estimators -p adaptigrip-controllers

.PHONY: bench test build lint fmt unit no-std examples criterion setup

## The benchmark table on the built-in objects.
bench:
	$(CARGO) run --release --quiet -- bench

## Build, formatting, lints, every test, the no_std build and the examples.
test: setup fmt lint unit no-std examples

setup:
	@rustup target list --installed 2>/dev/null | grep -q $(EMBEDDED_TARGET) || rustup target add $(EMBEDDED_TARGET)
	@rustup component list --installed 2>/dev/null | grep -q '^clippy' || rustup component add clippy
	@rustup component list --installed 2>/dev/null | grep -q '^rustfmt' || rustup component add rustfmt

build:
	$(CARGO) build --release

fmt:
	$(CARGO) fmt --all -- --check

lint:
	$(CARGO) clippy --workspace --all-targets --all-features -- -D warnings

unit:
	$(CARGO) test --workspace --all-features

no-std:
	$(CARGO) build $(NO_STD_CRATES) --no-default-features --target $(EMBEDDED_TARGET)

examples:
	$(CARGO) run --quiet --example compose
	$(CARGO) run --quiet --example custom_estimator --features testing

## Criterion benchmarks (closed-loop steps per second).
criterion:
	$(CARGO) bench --bench closed_loop
