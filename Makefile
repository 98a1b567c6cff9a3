# The two commands a fresh machine needs: `make bench` (the main job) and `make test`
# (everything CI checks). Both install what they need by themselves.

CARGO ?= cargo
EMBEDDED_TARGET := thumbv7em-none-eabihf
# Downloads and datasets live outside the checkout.
CACHE ?= $(or $(ADAPTIGRIP_CACHE),$(HOME)/.cache/adaptigrip)
# `make train`: seven stages, each a training run (training/train_full.sh) on its own dataset,
# the later ones starting from the previous stage's best.pt: the network overfits a fixed
# set (validation above training by 0.07 after 30 epochs on 8000 sequences), so each stage
# brings fresh sequences. Every dataset follows the paper's protocol, each sequence with its
# own force-noise level drawn from [0, 0.04] N, 30 % of the sequences recorded in closed loop
# (the PI tracking the profile through the simulated actuator after an approach: the signals
# the estimator sees when deployed); the features (adaptigrip-features-v2) are stored with it.
GEN_DATA_MIX := --noise-n 0 --noise-n-max 0.04 --closed-loop-fraction 0.3
# Stage 1, from scratch: 8000 sequences, 30 epochs (55 min here).
DATA_DIR ?= $(CACHE)/data/v2-seed11-noise0-0.04-closed0.3
TRAIN_OUT ?= $(CACHE)/train-v2
GEN_DATA_ARGS ?= --train 8000 --val 1000 --seed 11 $(GEN_DATA_MIX)
# Two data-parallel processes of one torch thread each (two threads in one process spin-wait
# badly when anything else runs on a 2-core machine), 16 sequences each per batch; the lr's
# cosine ends with the time budget. TRAIN_PROCESS_ARGS go to every stage: on a GPU machine
# TRAIN_PROCS=1 TRAIN_PROCESS_ARGS="--device cuda"; on several, TRAIN_PROCS=N (see
# training/README.md).
TRAIN_PROCS ?= 2
TRAIN_PROCESS_ARGS ?= --threads 1 --batch 16
TRAIN_ARGS ?= $(TRAIN_PROCESS_ARGS) --epochs 30 --max-minutes 75
# Stage 2: 12000 fresh sequences, a quarter of them noise-free (a clean sensor: the noise
# feature at its floor, which a level drawn from [0, 0.04] N almost never reaches), 20
# epochs at lr 1e-3 (53 min).
DATA2_DIR ?= $(CACHE)/data/v3-seed12-noise0-0.04-free0.25-closed0.3
TRAIN2_OUT ?= $(CACHE)/train-v3
GEN_DATA2_ARGS ?= --train 12000 --val 1000 --seed 12 $(GEN_DATA_MIX) --noise-free-fraction 0.25
TRAIN2_ARGS ?= $(TRAIN_PROCESS_ARGS) --epochs 20 --max-minutes 62 --lr 1e-3
# Stage 3: 24000 fresh sequences, lr 5e-4, the objective with the stability penalty (ln eta
# outside the PI's stability interval; training/README.md), 55 min.
DATA3_DIR ?= $(CACHE)/data/v3-seed13-24k-noise0-0.04-free0.25-closed0.3
TRAIN3_OUT ?= $(CACHE)/train-v4
GEN_DATA3_ARGS ?= --train 24000 --val 1000 --seed 13 $(GEN_DATA_MIX) --noise-free-fraction 0.25
TRAIN3_ARGS ?= $(TRAIN_PROCESS_ARGS) --epochs 15 --max-minutes 55 --lr 5e-4 --stability-weight 10
# Stage 4: 36000 fresh sequences, lr 4e-4, 60 min.
DATA4_DIR ?= $(CACHE)/data/v4-seed14-36k-noise0-0.04-free0.25-closed0.3
TRAIN4_OUT ?= $(CACHE)/train-v5
GEN_DATA4_ARGS ?= --train 36000 --val 1000 --seed 14 $(GEN_DATA_MIX) --noise-free-fraction 0.25
TRAIN4_ARGS ?= $(TRAIN_PROCESS_ARGS) --epochs 10 --max-minutes 60 --lr 4e-4 --stability-weight 10
# Stage 5: 24000 fresh sequences, 45 % in closed loop, half of those on random physical
# objects (`gen-data --physical-fraction`: the mechanics of the built-in library, which the
# generalized model reaches only through its k(F, t)), lr 3e-4, 45 min.
DATA5_DIR ?= $(CACHE)/data/v5-seed15-24k-noise0-0.04-free0.25-closed0.45-physical0.5
TRAIN5_OUT ?= $(CACHE)/train-v6
GEN_DATA5_ARGS ?= --train 24000 --val 1000 --seed 15 --noise-n 0 --noise-n-max 0.04 \
	--noise-free-fraction 0.25 --closed-loop-fraction 0.45 --physical-fraction 0.5
TRAIN5_ARGS ?= $(TRAIN_PROCESS_ARGS) --epochs 10 --max-minutes 45 --lr 3e-4 --stability-weight 10
# Stage 6: 24000 fresh sequences, 40 % in closed loop (half of those physical), and half of
# the closed-loop ones driven by stage 5's own network (`gen-data --loop-estimator`: the
# states its errors lead the loop into, one round of DAgger), lr 2e-4, 45 min.
DATA6_DIR ?= $(CACHE)/data/v6-seed16-24k-noise0-0.04-free0.25-closed0.4-physical0.5-driven0.5
TRAIN6_OUT ?= $(CACHE)/train-v7
GEN_DATA6_ARGS ?= --train 24000 --val 1000 --seed 16 --noise-n 0 --noise-n-max 0.04 \
	--noise-free-fraction 0.25 --closed-loop-fraction 0.4 --physical-fraction 0.5 \
	--loop-estimator lstm:$(TRAIN5_OUT)/lstm.onnx --loop-estimator-fraction 0.5
TRAIN6_ARGS ?= $(TRAIN_PROCESS_ARGS) --epochs 10 --max-minutes 45 --lr 2e-4 --stability-weight 10
# Stage 7: the second round, driven by stage 6's network, on 24000 fresh sequences (seed 17),
# and 70 % of the closed-loop targets start at a first target in [0.5, 3] N instead of the
# profile's 0.1 N (`--contact-step-fraction`: the step up from contact a grasp begins with),
# lr 2e-4, 45 min.
DATA7_DIR ?= $(CACHE)/data/v7-seed17-24k-noise0-0.04-free0.25-closed0.4-physical0.5-driven0.5-contact0.7
TRAIN7_OUT ?= $(CACHE)/train-v8
GEN_DATA7_ARGS ?= --train 24000 --val 1000 --seed 17 --noise-n 0 --noise-n-max 0.04 \
	--noise-free-fraction 0.25 --closed-loop-fraction 0.4 --physical-fraction 0.5 \
	--loop-estimator lstm:$(TRAIN6_OUT)/lstm.onnx --loop-estimator-fraction 0.5 \
	--contact-step-fraction 0.7
TRAIN7_ARGS ?= $(TRAIN_PROCESS_ARGS) --epochs 10 --max-minutes 45 --lr 2e-4 --stability-weight 10
# `make train-families`, stage 8 (after the seven, from INIT, stage 7's best.pt by default;
# the shipped v5's is models/best.pt): 16000 fresh sequences drawn across every generator
# family (`--families all`: four force profiles, five k(F) laws, four drifts, three starts;
# crates/plants/src/families.rs), otherwise stage 7's mix, half of the closed-loop ones driven
# by INIT's network, lr 2e-4, 40 min.
FAMILIES_INIT ?= $(TRAIN7_OUT)
DATA8_DIR ?= $(CACHE)/data/v8-seed18-16k-families-all
TRAIN8_OUT ?= $(CACHE)/train-v9
GEN_DATA8_ARGS ?= --train 16000 --val 1000 --seed 18 --families all --noise-n 0 --noise-n-max 0.04 \
	--noise-free-fraction 0.25 --closed-loop-fraction 0.4 --physical-fraction 0.5 \
	--loop-estimator lstm:$(FAMILIES_INIT)/lstm.onnx --loop-estimator-fraction 0.5 \
	--contact-step-fraction 0.7
TRAIN8_ARGS ?= $(TRAIN_PROCESS_ARGS) --epochs 10 --max-minutes 40 --lr 2e-4 --stability-weight 10
# `make lofo LOFO_FAMILY=F`: leave one family out. Stage 8 without F (12000 sequences of every
# other family, seed 19, 20 min from FAMILIES_INIT, a network that never saw a non-paper
# family), then scored on F alone and on the paper generator (400 sequences each, seed 2031).
LOFO_FAMILY ?= profile:steps
LOFO_TAG = $(subst :,-,$(LOFO_FAMILY))
LOFO_DATA_DIR ?= $(CACHE)/data/lofo-$(LOFO_TAG)-seed19-12k
LOFO_OUT ?= $(CACHE)/lofo-$(LOFO_TAG)
GEN_LOFO_ARGS ?= --train 12000 --val 500 --seed 19 --families all,-$(LOFO_FAMILY) --noise-n 0 \
	--noise-n-max 0.04 --noise-free-fraction 0.25 --closed-loop-fraction 0.4 --physical-fraction 0.5 \
	--loop-estimator lstm:$(FAMILIES_INIT)/lstm.onnx --loop-estimator-fraction 0.5 \
	--contact-step-fraction 0.7
LOFO_TRAIN_ARGS ?= $(TRAIN_PROCESS_ARGS) --epochs 10 --max-minutes 20 --lr 2e-4 --stability-weight 10
# Where `make train` copies the result (with best.pt, to go on training it): models/, the
# shipped model (v5 came from this recipe); `make train MODEL_DIR=DIR` writes it elsewhere.
MODEL_DIR ?= models
MODEL_FILES := lstm.onnx lstm.json lstm.bin fixture.json loss_curve.svg history.json
NO_STD_CRATES := -p adaptigrip-core -p adaptigrip-stability -p adaptigrip-estimators -p adaptigrip-controllers -p adaptigrip-hw-stm32
FIRMWARE_DIR := crates/hw-stm32/firmware
FIRMWARE_OUT := $(FIRMWARE_DIR)/target/$(EMBEDDED_TARGET)/release
FIRMWARE_BOARD_OUT := $(FIRMWARE_DIR)/target/board/$(EMBEDDED_TARGET)/release
FIRMWARE_HIL_OUT := $(FIRMWARE_DIR)/target/hil/$(EMBEDDED_TARGET)/release
FIRMWARE_IMAGES := adaptigrip-firmware-designed
TEMPLATE_DIR := examples/firmware-custom
TEMPLATE_ELF := $(TEMPLATE_DIR)/target/$(EMBEDDED_TARGET)/release/firmware-custom

.PHONY: bench bench-rig round-trip device-round-trip test build lint fmt unit lean no-std examples docs package criterion setup onnxruntime train train-families lofo test-training firmware e2e qemu python python-test python-bench

## The benchmark table on the built-in objects.
bench: onnxruntime
	$(CARGO) run --release --quiet -- bench --seeds 3

## The benchmark under the rig preset (sensor delay and filter, backlash, jitter, more noise):
## the default combinations, the lag-designed ones among them.
bench-rig: onnxruntime
	$(CARGO) run --release --quiet -- bench --conditions rig --seeds 3

## The user's round trip on three rigs the identification is not told: record with the relay
## experiment, identify, design for what was identified, bench under the true conditions.
round-trip: onnxruntime
	$(CARGO) run --release --quiet --example rig_round_trip --features sim,identify,lstm

## The same round trip on the device: the firmware in the loop records the relay experiment
## (host mode), `identify`, the designed loop configured onboard, its bench in the loop.
device-round-trip: firmware onnxruntime
	$(CARGO) run --release --quiet --example device_round_trip --features deploy,identify,lstm

## ONNX Runtime's shared library (from the onnxruntime==1.31.1 wheel), for the LSTM estimator.
onnxruntime:
	@ADAPTIGRIP_CACHE="$(CACHE)" tools/provision-onnxruntime.sh

## Build, formatting, lints, every test (all features, and the lean library build), the
## no_std build, the examples, the docs, the packages and the end-to-end tests.
test: setup fmt lint unit lean no-std examples docs package e2e python-test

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
	cd $(FIRMWARE_DIR) && $(CARGO) clippy --release --quiet --no-default-features --features board --target-dir target/board -- -D warnings
	cd $(FIRMWARE_DIR) && $(CARGO) clippy --release --quiet --no-default-features --features hil --target-dir target/hil -- -D warnings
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

## The no_std crates for the MCU, and core with `alloc` (traces and metrics on a board
## with a heap).
no-std:
	$(CARGO) build $(NO_STD_CRATES) --no-default-features --target $(EMBEDDED_TARGET)
	$(CARGO) build -p adaptigrip-core --no-default-features --features alloc --target $(EMBEDDED_TARGET)

## The gripper firmware for the STM32F405: the built-in image, which builds every built-in
## combination the device carries from the design the host sends (lsm, kalman, lstm with its
## weights compiled in from models/lstm.bin, fixed:K; @lag; the PI with any gains and
## feed-forward), for the emulated board (run under QEMU by `run --emulated` and the
## end-to-end tests), the real board and hardware in the loop, and the template of a user's
## own image (examples/firmware-custom). Prints flash (text + data) and static RAM (data +
## bss) of each, and fails if the built-in image exceeds its budgets (512 KiB flash, 64 KiB
## static RAM).
firmware: setup
	cd $(FIRMWARE_DIR) && $(CARGO) build --release --quiet
	cd $(FIRMWARE_DIR) && $(CARGO) build --release --quiet --no-default-features --features board --target-dir target/board
	cd $(FIRMWARE_DIR) && $(CARGO) build --release --quiet --no-default-features --features hil --target-dir target/hil
	cd $(TEMPLATE_DIR) && $(CARGO) build --release --quiet
	@printf '%-44s %12s %16s\n' image "flash (B)" "static RAM (B)"
	@for f in $(FIRMWARE_IMAGES:%=$(FIRMWARE_OUT)/%) $(FIRMWARE_IMAGES:%=$(FIRMWARE_BOARD_OUT)/%) $(FIRMWARE_IMAGES:%=$(FIRMWARE_HIL_OUT)/%) $(TEMPLATE_ELF); do \
	  size $$f | awk -v name="$$(echo $$f | sed 's|.*/target/board/.*/|board: |; s|.*/target/hil/.*/|hil: |; s|.*/||')" \
	    'NR == 2 { printf "%-44s %12d %16d\n", name, $$1 + $$2, $$2 + $$3 }'; done
	@size $(FIRMWARE_OUT)/adaptigrip-firmware-designed | awk 'NR == 2 && ($$1 + $$2 > 512 * 1024 || $$2 + $$3 > 64 * 1024) { print "the built-in image exceeds its budget"; exit 1 }'

qemu:
	@tools/provision-qemu.sh

## End-to-end: the host driver against the firmware binary booted in QEMU (over a TCP socket
## and over a pseudo-terminal, the serial-port path), one test at a time.
e2e: firmware qemu onnxruntime
	$(CARGO) test --release --test e2e --test e2e_serial -- --test-threads=1

## The Python package (crates/python): its wheel, built by maturin into target/wheels, and
## installed with its test requirements into a fresh virtual environment, target/python-venv.
python:
	@tools/python-wheel.sh > /dev/null

## pytest against the installed wheel: the runners give the command line's figures, Python
## estimators and controllers in the loop (benched, property-tested, raising), a Python
## estimator in host mode on the firmware under QEMU, the README's Python example.
python-test: python firmware qemu onnxruntime
	$(CARGO) build --release --quiet
	target/python-venv/bin/python -m pytest crates/python/tests -q

## A Python estimator's cost per control step beside the native lsm's (median wall times).
python-bench: python
	target/python-venv/bin/python crates/python/bench/overhead.py

examples: onnxruntime
	$(CARGO) run --quiet --example compose --features sim
	$(CARGO) run --quiet --example custom_estimator --no-default-features --features testing
	$(CARGO) run --release --quiet --example bench_custom

## Criterion benchmarks: closed-loop steps per second; estimator update and control-step
## latency (median, then p99 of single calls); the MPC's two paths (closed form, clarabel).
criterion: onnxruntime
	$(CARGO) bench --bench closed_loop
	$(CARGO) bench --bench estimators
	$(CARGO) bench -p adaptigrip-controllers --features mpc --bench mpc

## Train the LSTM (gated 2 x 64 on adaptigrip-features-v2) in the seven stages above, each
## dataset generated once, and copy the result into MODEL_DIR (about 6 h on 2 cores).
# $(call train_stage,DATA_DIR,GEN_DATA_ARGS,OUT,TRAIN_ARGS): one stage, its dataset made once.
define train_stage
	test -f $(1)/manifest.json || target/release/adaptigrip gen-data $(2) --out $(1)
	TRAIN_PROCS=$(TRAIN_PROCS) training/train_full.sh $(1) $(3) $(4)
endef
train: onnxruntime
	$(CARGO) build --release --quiet
	$(call train_stage,$(DATA_DIR),$(GEN_DATA_ARGS),$(TRAIN_OUT),$(TRAIN_ARGS))
	$(call train_stage,$(DATA2_DIR),$(GEN_DATA2_ARGS),$(TRAIN2_OUT),$(TRAIN2_ARGS) --init $(TRAIN_OUT)/best.pt)
	$(call train_stage,$(DATA3_DIR),$(GEN_DATA3_ARGS),$(TRAIN3_OUT),$(TRAIN3_ARGS) --init $(TRAIN2_OUT)/best.pt)
	$(call train_stage,$(DATA4_DIR),$(GEN_DATA4_ARGS),$(TRAIN4_OUT),$(TRAIN4_ARGS) --init $(TRAIN3_OUT)/best.pt)
	$(call train_stage,$(DATA5_DIR),$(GEN_DATA5_ARGS),$(TRAIN5_OUT),$(TRAIN5_ARGS) --init $(TRAIN4_OUT)/best.pt)
	$(call train_stage,$(DATA6_DIR),$(GEN_DATA6_ARGS),$(TRAIN6_OUT),$(TRAIN6_ARGS) --init $(TRAIN5_OUT)/best.pt)
	$(call train_stage,$(DATA7_DIR),$(GEN_DATA7_ARGS),$(TRAIN7_OUT),$(TRAIN7_ARGS) --init $(TRAIN6_OUT)/best.pt)
	mkdir -p $(MODEL_DIR)
	for f in $(MODEL_FILES) best.pt; do cp $(TRAIN7_OUT)/$$f $(MODEL_DIR)/$$f; done
	target/release/adaptigrip check-model --model $(MODEL_DIR)/lstm.onnx --fixture $(MODEL_DIR)/fixture.json

train-families: onnxruntime
	$(CARGO) build --release --quiet
	$(call train_stage,$(DATA8_DIR),$(GEN_DATA8_ARGS),$(TRAIN8_OUT),$(TRAIN8_ARGS) --init $(FAMILIES_INIT)/best.pt)
	target/release/adaptigrip check-model --model $(TRAIN8_OUT)/lstm.onnx --fixture $(TRAIN8_OUT)/fixture.json

lofo: onnxruntime
	$(CARGO) build --release --quiet
	$(call train_stage,$(LOFO_DATA_DIR),$(GEN_LOFO_ARGS),$(LOFO_OUT),$(LOFO_TRAIN_ARGS) --init $(FAMILIES_INIT)/best.pt)
	target/release/adaptigrip eval-estimators --each-family --count 400 --seed 2031 \
		--families paper,$(LOFO_FAMILY) --model $(LOFO_OUT)/lstm.onnx --json > $(LOFO_OUT)/held_out.json
	cat $(LOFO_OUT)/held_out.json

## Smoke test of the training side: tiny data, tiny network, one epoch, export, Rust parity;
## then the same under torchrun with 2 processes (DistributedDataParallel, gloo on CPU).
test-training: onnxruntime
	$(CARGO) build --release --quiet
	"$$(training/setup_venv.sh | tail -n 1)/bin/python" training/test_common.py
	rm -rf $(CACHE)/smoke && mkdir -p $(CACHE)/smoke
	target/release/adaptigrip gen-data --train 48 --val 24 --seed 3 --out $(CACHE)/smoke/data
	training/smoke.sh $(CACHE)/smoke/data $(CACHE)/smoke/model
	target/release/adaptigrip check-model --model $(CACHE)/smoke/model/lstm.onnx --fixture $(CACHE)/smoke/model/fixture.json
	training/smoke_ddp.sh $(CACHE)/smoke/data $(CACHE)/smoke/ddp
	target/release/adaptigrip check-model --model $(CACHE)/smoke/ddp/lstm.onnx --fixture $(CACHE)/smoke/ddp/fixture.json
