# The two commands a fresh machine needs: `make bench` (the main job) and `make test`
# (everything CI checks). Both install what they need by themselves.

CARGO ?= cargo
EMBEDDED_TARGET := thumbv7em-none-eabihf
# Downloads and datasets live outside the checkout.
CACHE ?= $(or $(ADAPTIGRIP_CACHE),$(HOME)/.cache/adaptigrip)
DATA_DIR ?= $(CACHE)/data/paper-seed1
NOISY_DATA_DIR ?= $(CACHE)/data/paper-seed4-noise0-0.04
LOOP_DATA_DIR ?= $(CACHE)/data/paper-seed6-noise0-0.04-closed0.5
CLEAN_OUT ?= $(CACHE)/train-clean
NOISY_OUT ?= $(CACHE)/train-out
TRAIN_OUT ?= $(CACHE)/train-loop
# The settings the shipped model was trained with (one torch thread: two threads spin-wait
# badly when anything else runs on a 2-core machine). Stage 1 learns the clean protocol;
# stage 2 fine-tunes it on sequences whose force noise is drawn per sequence from
# [0, 0.04] N, so the shipped model holds up under the bench's 0.02 N sensor noise; stage 3
# fine-tunes that on a dataset half of whose sequences are recorded in closed loop (the PI
# tracking the profile through the simulated actuator), the signals it sees when deployed.
TRAIN_ARGS ?= --threads 1 --epochs 30 --max-minutes 78
FINETUNE_ARGS ?= --threads 1 --epochs 28 --lr 1e-3 --max-minutes 75
LOOP_ARGS ?= --threads 1 --epochs 12 --lr 1e-3 --max-minutes 40
MODEL_FILES := lstm.onnx lstm.json lstm.bin fixture.json loss_curve.svg history.json
NO_STD_CRATES := -p adaptigrip-core -p adaptigrip-estimators -p adaptigrip-controllers -p adaptigrip-hw-stm32
FIRMWARE_DIR := crates/hw-stm32/firmware
FIRMWARE_OUT := $(FIRMWARE_DIR)/target/$(EMBEDDED_TARGET)/release
FIRMWARE_BOARD_OUT := $(FIRMWARE_DIR)/target/board/$(EMBEDDED_TARGET)/release
FIRMWARE_IMAGES := adaptigrip-firmware-lsm-pi adaptigrip-firmware-kalman-pi adaptigrip-firmware-lstm-pi
TEMPLATE_DIR := examples/firmware-custom
TEMPLATE_ELF := $(TEMPLATE_DIR)/target/$(EMBEDDED_TARGET)/release/firmware-custom

.PHONY: bench test build lint fmt unit lean no-std examples docs package criterion setup onnxruntime train train-clean train-noisy test-training firmware e2e qemu

## The benchmark table on the built-in objects.
bench: onnxruntime
	$(CARGO) run --release --quiet -- bench --seeds 3

## ONNX Runtime's shared library (from the onnxruntime==1.31.1 wheel), for the LSTM estimator.
onnxruntime:
	@ADAPTIGRIP_CACHE="$(CACHE)" tools/provision-onnxruntime.sh

## Build, formatting, lints, every test (all features, and the lean library build), the
## no_std build, the examples, the docs, the packages and the end-to-end tests.
test: setup fmt lint unit lean no-std examples docs package e2e

setup:
	@rustup target list --installed 2>/dev/null | grep -q $(EMBEDDED_TARGET) || rustup target add $(EMBEDDED_TARGET)
	@rustup component list --installed 2>/dev/null | grep -q '^clippy' || rustup component add clippy
	@rustup component list --installed 2>/dev/null | grep -q '^rustfmt' || rustup component add rustfmt

build:
	$(CARGO) build --release

fmt:
	$(CARGO) fmt --all -- --check
	cd $(FIRMWARE_DIR) && $(CARGO) fmt -- --check
	cd $(TEMPLATE_DIR) && $(CARGO) fmt -- --check

lint:
	$(CARGO) clippy --workspace --all-targets --all-features -- -D warnings
	cd $(FIRMWARE_DIR) && $(CARGO) clippy --release --quiet -- -D warnings
	cd $(FIRMWARE_DIR) && $(CARGO) clippy --release --quiet --no-default-features --target-dir target/board -- -D warnings
	cd $(TEMPLATE_DIR) && $(CARGO) clippy --release --quiet -- -D warnings

unit: onnxruntime
	$(CARGO) test --workspace --all-features

## The library as a user who turns the command line off gets it: the facade with only the
## property-test helpers, and the runners without rayon, ONNX Runtime or clarabel.
lean:
	$(CARGO) test -p adaptigrip --no-default-features --features testing
	$(CARGO) test -p adaptigrip-sim --no-default-features

## The API docs, warnings as errors (broken links, missing docs).
docs:
	RUSTDOCFLAGS="-D warnings" $(CARGO) doc --workspace --no-deps --all-features

## Every crate packages as it would be published (training/ and build output left out).
package:
	$(CARGO) package --workspace --no-verify --allow-dirty --quiet
	@for f in target/package/*.crate; do printf '%s: ' $$f; tar tzf $$f | wc -l; done

no-std:
	$(CARGO) build $(NO_STD_CRATES) --no-default-features --target $(EMBEDDED_TARGET)

## The gripper firmware for the STM32F405: one image per built-in combination (lsm+pi,
## kalman+pi, lstm+pi, the LSTM's weights compiled in from models/lstm.bin) for the emulated
## board (run under QEMU by `run --emulated` and the end-to-end tests) and for the real
## board, and the template of a user's own image (examples/firmware-custom). Prints flash
## (text + data) and static RAM (data + bss) of each, and fails if the LSTM image exceeds
## its budgets (512 KiB flash, 64 KiB static RAM).
firmware: setup
	cd $(FIRMWARE_DIR) && $(CARGO) build --release --quiet
	cd $(FIRMWARE_DIR) && $(CARGO) build --release --quiet --no-default-features --target-dir target/board
	cd $(TEMPLATE_DIR) && $(CARGO) build --release --quiet
	@printf '%-44s %12s %16s\n' image "flash (B)" "static RAM (B)"
	@for f in $(FIRMWARE_IMAGES:%=$(FIRMWARE_OUT)/%) $(FIRMWARE_IMAGES:%=$(FIRMWARE_BOARD_OUT)/%) $(TEMPLATE_ELF); do \
	  size $$f | awk -v name="$$(echo $$f | sed 's|.*/target/board/.*/|board: |; s|.*/||')" \
	    'NR == 2 { printf "%-44s %12d %16d\n", name, $$1 + $$2, $$2 + $$3 }'; done
	@size $(FIRMWARE_OUT)/adaptigrip-firmware-lstm-pi | awk 'NR == 2 && ($$1 + $$2 > 512 * 1024 || $$2 + $$3 > 64 * 1024) { print "the lstm+pi image exceeds its budget"; exit 1 }'

qemu:
	@tools/provision-qemu.sh

## End-to-end: the host driver against the firmware binary booted in QEMU (over a TCP socket
## and over a pseudo-terminal, the serial-port path), one test at a time.
e2e: firmware qemu onnxruntime
	$(CARGO) test --release --test e2e --test e2e_serial -- --test-threads=1

examples: onnxruntime
	$(CARGO) run --quiet --example compose --features sim
	$(CARGO) run --quiet --example custom_estimator --no-default-features --features testing
	$(CARGO) run --release --quiet --example bench_custom

## Criterion benchmarks: closed-loop steps per second; estimator update and control-step
## latency (median, then p99 of single calls).
criterion: onnxruntime
	$(CARGO) bench --bench closed_loop
	$(CARGO) bench --bench estimators

## Train the shipped LSTM on the paper's protocol (8000 + 2000 sequences per stage) and copy
## it into models/: stage 1 on clean data (seed 1, TRAIN_ARGS), stage 2 fine-tuned from it on
## noisy data (seed 4, FINETUNE_ARGS), stage 3 fine-tuned from that on half closed-loop data
## (seed 6, LOOP_ARGS). A stage reruns only when its best.pt is missing (`make train-clean`,
## `make train-noisy` force them).
train: onnxruntime $(NOISY_OUT)/best.pt
	$(CARGO) build --release --quiet
	test -f $(LOOP_DATA_DIR)/manifest.json || target/release/adaptigrip gen-data --train 8000 --val 2000 --seed 6 --noise-n 0 --noise-n-max 0.04 --closed-loop-fraction 0.5 --out $(LOOP_DATA_DIR)
	training/train_full.sh $(LOOP_DATA_DIR) $(TRAIN_OUT) --init $(NOISY_OUT)/best.pt $(LOOP_ARGS)
	for f in $(MODEL_FILES); do cp $(TRAIN_OUT)/$$f models/$$f; done
	target/release/adaptigrip check-model --model models/lstm.onnx --fixture models/fixture.json

$(NOISY_OUT)/best.pt: | $(CLEAN_OUT)/best.pt
	$(MAKE) train-noisy
train-noisy: onnxruntime
	$(CARGO) build --release --quiet
	test -f $(NOISY_DATA_DIR)/manifest.json || target/release/adaptigrip gen-data --train 8000 --val 2000 --seed 4 --noise-n 0 --noise-n-max 0.04 --out $(NOISY_DATA_DIR)
	training/train_full.sh $(NOISY_DATA_DIR) $(NOISY_OUT) --init $(CLEAN_OUT)/best.pt $(FINETUNE_ARGS)

$(CLEAN_OUT)/best.pt:
	$(MAKE) train-clean
train-clean: onnxruntime
	$(CARGO) build --release --quiet
	test -f $(DATA_DIR)/manifest.json || target/release/adaptigrip gen-data --train 8000 --val 2000 --seed 1 --out $(DATA_DIR)
	training/train_full.sh $(DATA_DIR) $(CLEAN_OUT) $(TRAIN_ARGS)

## Smoke test of the training side: tiny data, tiny network, one epoch, export, Rust parity.
test-training: onnxruntime
	$(CARGO) build --release --quiet
	rm -rf $(CACHE)/smoke && mkdir -p $(CACHE)/smoke
	target/release/adaptigrip gen-data --train 48 --val 24 --seed 3 --out $(CACHE)/smoke/data
	training/smoke.sh $(CACHE)/smoke/data $(CACHE)/smoke/model
	target/release/adaptigrip check-model --model $(CACHE)/smoke/model/lstm.onnx --fixture $(CACHE)/smoke/model/fixture.json
