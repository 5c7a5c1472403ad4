# cloudloop — the two commands: `make demo`, `make test`.
CARGO ?= cargo
TARGET := $(or $(CARGO_TARGET_DIR),target)
BIN := $(TARGET)/debug
# The Python module: a venv with maturin, pytest and numpy, the crate built in its own target dir.
VENV ?= $(TARGET)/venv
PY_TARGET := $(abspath $(TARGET))/python
OUT ?= out/demo
DEMO_FRAMES ?= 120
DEMO_SIZE ?= 256x256
# The demo's sample: the finer Mantaflow cumulus (53x53x80; samples/mantaflow-cumulus/README.md)
# and its extinction, the 1.5 per voxel that suits the 32x32x48 steady sample scaled to the finer
# voxel (1.5 x 0.075 / 0.125 = 0.9): the same cloud, the same look, more detail.
SAMPLE ?= samples/mantaflow-cumulus
DEMO_EXTINCTION ?= 0.9
# The demo's sun: high behind the cloud, to the left of the camera (lit top, darker base, a
# bright rim toward the sun); 16-bit attenuation for the multiple-scattering octaves.
DEMO_SUN ?= -0.5,0.45,0.74
DEMO_SKYLIGHT ?= 16

.PHONY: all build test demo blender-render bench bench-quick fmt clippy fuzz-build check-aarch64 python-env \
	python-test clean

all: build

# One profile (dev, optimised: see Cargo.toml) for tests, the demo and CI. `test` builds with
# --all-targets so the binaries get the same features as the test build (dev-dependencies unify
# features: building only --bins first would build the wgpu stack twice).
build:
	$(CARGO) build --workspace --bins

test:
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings
	$(CARGO) build --workspace --all-targets
	$(CARGO) test --workspace
	$(MAKE) --no-print-directory fuzz-build
	$(MAKE) --no-print-directory python-test

# `pip install ./python` into the venv (maturin builds the PyO3 crate, outside the workspace).
python-env:
	test -x $(VENV)/bin/python || python3 -m venv $(VENV)
	$(VENV)/bin/python -m pip install -q maturin pytest numpy
	PATH="$(abspath $(VENV))/bin:$$PATH" CARGO_TARGET_DIR=$(PY_TARGET) \
		$(VENV)/bin/python -m pip install -q --no-build-isolation ./python

# pytest exits 5 when it collects no tests: make fails on that too.
python-test: python-env
	CLOUDLOOP_BIN_DIR=$(abspath $(BIN)) $(VENV)/bin/python -m pytest -q -p no:cacheprovider python/tests

# The kernels dispatch per ISA on x86-64 only; the same crates must build for aarch64 (baseline
# path only). Needs `rustup target add aarch64-unknown-linux-gnu` and a C cross compiler for
# zstd-sys (Debian: gcc-aarch64-linux-gnu).
check-aarch64:
	CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc $(CARGO) check --target aarch64-unknown-linux-gnu \
		-p cloudloop-isa -p cloudloop-bake -p cloudloop-player

# The fuzz target builds on stable; running it over the committed seeds is a smoke test.
# Real fuzzing: RUSTC_BOOTSTRAP=1 cargo fuzz run package fuzz/corpus/package fuzz/corpus-seed
fuzz-build:
	$(CARGO) run --manifest-path fuzz/Cargo.toml --bin package -- fuzz/corpus-seed/*

demo: build
	@mkdir -p $(OUT)
	$(BIN)/cloudloop-bake $(SAMPLE) -o $(OUT)/cloud.cloudloop --extinction $(DEMO_EXTINCTION) \
		--attenuation-bits 16 --skylight $(DEMO_SKYLIGHT) --sun $(DEMO_SUN)
	$(BIN)/cloudloop-play inspect $(OUT)/cloud.cloudloop
	$(BIN)/cloudloop-play render $(OUT)/cloud.cloudloop --frames $(DEMO_FRAMES) --seed 7 \
		--size $(DEMO_SIZE) --fov 28 --out $(OUT)/frames --force --gif $(OUT)/cloud.gif
	@echo "demo: package $(OUT)/cloud.cloudloop, frames $(OUT)/frames/, animation $(OUT)/cloud.gif"

# Export a seamless 60-frame loop as OpenVDB and render one of its frames with Blender's Cycles
# (needs `blender`, Debian 3.4).
BLENDER_OUT ?= out/blender
blender-render: build
	@mkdir -p $(BLENDER_OUT)
	$(BIN)/cloudloop-bake $(SAMPLE) -o $(BLENDER_OUT)/cloud.cloudloop
	$(BIN)/cloudloop-play loop $(BLENDER_OUT)/cloud.cloudloop --length 60 \
		--out $(BLENDER_OUT)/vdb --format vdb --force
	blender -b --factory-startup --python vdbout/tools/blender_render.py -- \
		$(BLENDER_OUT)/vdb/frame_000029.vdb $(BLENDER_OUT)/render.png 96 640
	@echo "blender-render: $(BLENDER_OUT)/render.png"

bench: python-env
	$(CARGO) build --release --workspace --bins --lib
	CLOUDLOOP_PYTHON=$(abspath $(VENV))/bin/python $(CARGO) run --release -p cloudloop-bench -- --full

bench-quick: python-env
	$(CARGO) build --release --workspace --bins --lib
	CLOUDLOOP_PYTHON=$(abspath $(VENV))/bin/python $(CARGO) run --release -p cloudloop-bench -- --quick

fmt:
	$(CARGO) fmt --all

clean:
	$(CARGO) clean
	rm -rf out
