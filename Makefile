# darl — the two commands are `make run` and `make test`; both set everything up first.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.darl-installed
BIN := target/release/darl
TASK ?=

export LIBTORCH_USE_PYTORCH := 1
export PYO3_PYTHON := $(abspath $(PY))
export VIRTUAL_ENV := $(abspath $(VENV))
export PATH := $(abspath $(VENV))/bin:$(PATH)

.PHONY: setup build run test bench clean-venv

setup: $(STAMP) build

# The venv is (re)made whenever requirements change; the stamp holds their hash.
$(STAMP): py/requirements.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r py/requirements.txt
	@sha256sum py/requirements.txt > $(STAMP)

build: $(STAMP)
	cargo build --release

run: setup
	$(BIN) info
	$(BIN) eval --task hopper-random-v2 --policy random --episodes 20 --seed 0
	$(BIN) eval --task halfcheetah-random-v2 --policy random --episodes 10 --seed 0
	$(BIN) eval --task walker2d-random-v2 --policy random --episodes 20 --seed 0

test: setup
	cargo test --release -- --test-threads=2

clean-venv:
	rm -rf $(VENV)
