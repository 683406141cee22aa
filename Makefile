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

.PHONY: setup build run test test-slurm bench bench-real bench-bf16 bench-offline results lint clean-venv

setup: $(STAMP) build

# The venv is (re)made whenever requirements change; the stamp holds their hash.
$(STAMP): py/requirements.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r py/requirements.txt
	@sha256sum py/requirements.txt > $(STAMP)

build: $(STAMP)
	cargo build --release

# The main job: generate the default dataset (hopper random, D4RL's recipe and size) while the
# Fig. 1 toy draws DARL's estimator, then train darl and td3bc side by side (one libtorch thread
# each), evaluate, tabulate, plot, and print the context of the fresh table: its budget as a
# share of the full config's, the committed campaign's verdicts (results/table3-gen) and the
# toy's AUROC. `make run TASK=hopper-medium-v2` runs a real D4RL task (file in ~/.d4rl/datasets).
RUN_STEPS ?= 10000
RUN_EVAL ?= 2000
RUN_SEED ?= 0
RUN_SIZE ?= 1000000
RUN_DIR := results/default
RUN_TASK := $(if $(TASK),$(TASK),hopper-random-gen-v2)
RUN_ALGOS := darl td3bc

run: setup
	$(BIN) info
	@mkdir -p $(RUN_DIR)/logs
	@echo "darl toy (Fig. 1) -> $(RUN_DIR)/toy, beside the dataset; log $(RUN_DIR)/logs/toy.log"
	@OMP_NUM_THREADS=1 $(BIN) toy --out $(RUN_DIR)/toy > $(RUN_DIR)/logs/toy.log 2>&1 & toy=$$!; \
	  $(if $(TASK),true,$(BIN) collect --task hopper --level random --size $(RUN_SIZE) --seed $(RUN_SEED)); c=$$?; \
	  wait $$toy || { echo "darl toy failed: $(RUN_DIR)/logs/toy.log"; tail -5 $(RUN_DIR)/logs/toy.log; exit 1; }; exit $$c
	$(BIN) dataset info $(if $(TASK),$(TASK),data/hopper-random-gen-v2.hdf5) --task $(RUN_TASK)
	@set -o pipefail; pids=; for algo in $(RUN_ALGOS); do \
	  ( $(BIN) train --config configs/$$algo/$(RUN_TASK).yaml --resume $(RUN_DIR)/runs/$$algo-$(RUN_TASK)-s$(RUN_SEED) \
	      --steps $(RUN_STEPS) --eval-every $(RUN_EVAL) --seed $(RUN_SEED) --set train.threads=1 2>&1 \
	    | sed -u "s/^/[$$algo] /" ) & pids="$$pids $$!"; \
	done; fail=0; for p in $$pids; do wait $$p || fail=1; done; exit $$fail
	$(BIN) table $(RUN_DIR)/runs --paper --out $(RUN_DIR)/table.md
	$(BIN) plot $(RUN_DIR)/runs --out $(RUN_DIR)
	@cat $(RUN_DIR)/table.md
	@echo
	@$(BIN) context $(RUN_DIR)/runs --full-config configs/darl/$(RUN_TASK).yaml \
	  --verdicts results/table3-gen/compare.md --campaign results/sweeps/table3-gen --curves $(RUN_DIR)
	@echo "toy (Fig. 1): AUROC of telling far from near (state, action) cells by each estimator's uncertainty; picture $(RUN_DIR)/toy/toy_uncertainty.png"
	@grep AUROC $(RUN_DIR)/logs/toy.log | sed 's|^|  |'
	@echo "results: $(RUN_DIR)/table.md and $(RUN_DIR)/*.png (runs in $(RUN_DIR)/runs, toy in $(RUN_DIR)/toy)"

test: setup
	cargo test --release -- --test-threads=2

# Benchmarks (never part of `make test`): the PyTorch peer, then darl, same cases and sizes;
# prints darl / eager peer and darl / torch.compile peer per case and writes results/bench.md (+ the JSON files).
bench: setup
	$(BIN) collect --task hopper --level random --size 1000000 --seed 0
	$(PY) bench/peer_pytorch.py --json > results/bench-peer.json
	$(PY) bench/peer_pytorch.py --compile --json > results/bench-peer-compiled.json
	$(BIN) bench --json --peer results/bench-peer.json --peer-compiled results/bench-peer-compiled.json \
	  --out results/bench.md > results/bench-darl.json
	$(BIN) bench --case packing --out results/bench-packing.md > /dev/null
	$(MAKE) --no-print-directory bench-real
	$(MAKE) --no-print-directory bench-offline
	$(BIN) bench --case sac --threads 1 --out results/bench-sac.json > /dev/null
	@cat results/bench.md results/bench-packing.md results/bench-real.md results/bench-offline.md

# The IQL and CQL updates (issue 59) at one thread, against an eager and a compiled PyTorch peer
# of the same update (bench/peer_offline.py), Hopper sizes, 200,000 synthetic rows.
bench-offline: setup
	$(PY) bench/peer_offline.py --case offline --threads 1 --json > results/bench-offline-peer.json
	$(PY) bench/peer_offline.py --case offline --threads 1 --compile --json > results/bench-offline-peer-compiled.json
	$(BIN) bench --case offline --threads 1 --dataset-size 200000 --peer results/bench-offline-peer.json \
	  --peer-compiled results/bench-offline-peer-compiled.json --out results/bench-offline.md > /dev/null

# The campaigns' workload (issue 57): darl, tqc and td3bc on the real generated hopper random set
# and on 1M synthetic rows, at one thread and at two, against both peers; then the stage profile
# of one darl and one tqc update on the real set at one thread. Run it on a quiet machine.
REAL := data/hopper-random-gen-v2.hdf5
bench-real: setup
	$(BIN) collect --task hopper --level random --size 1000000 --seed 0
	@for t in 1 2; do \
	  $(PY) bench/peer_pytorch.py --real-suite $(REAL) --threads $$t > results/bench-real-peer-$${t}t.json && \
	  $(PY) bench/peer_pytorch.py --real-suite $(REAL) --threads $$t --compile > results/bench-real-peer-compiled-$${t}t.json && \
	  $(BIN) bench --case real --dataset $(REAL) --threads $$t --peer results/bench-real-peer-$${t}t.json \
	    --peer-compiled results/bench-real-peer-compiled-$${t}t.json --out results/bench-real-$${t}t.md > /dev/null || exit 1; \
	done
	@{ echo "# darl bench: the campaigns' workload"; echo; echo "Written by \`make bench-real\`."; echo; \
	  cat results/bench-real-1t.md; echo; cat results/bench-real-2t.md; } > results/bench-real.md
	@mkdir -p results/profile
	$(BIN) bench --case profile --dataset $(REAL) --threads 1 --seconds 25 --out results/profile/darl-hopper-random-gen-1t.md > /dev/null
	$(BIN) bench --case profile-tqc --dataset $(REAL) --threads 1 --seconds 25 --out results/profile/tqc-hopper-random-gen-1t.md > /dev/null

# Rewrites the generated result tables in README.md and results/README.md from the committed
# results/*/table.{csv,md} (`make test` checks that they match: readme_tables_match_results).
results: build
	$(BIN) readme

# The smoke sweep on a real one-node Slurm cluster on localhost (installs slurm-wlm and munge
# with apt when missing; needs root). Called by .ci/run after `make test`.
test-slurm: setup
	bash tests/slurm.sh

# Formatting and clippy with warnings as errors (not part of `make test`: a newer toolchain's
# new lints must not fail CI). Clean at the commit that added it (rustc 1.95).
lint: $(STAMP)
	cargo fmt --all --check
	cargo clippy --release --all-targets -- -D warnings

clean-venv:
	rm -rf $(VENV)

# bf16 against fp32 in one run (issue 57): darl's updates and the compiled peer's DARL update under
# bf16 autocast, one thread, on the real set and 1M synthetic rows. Only where bf16 is native
# (`darl info`'s bf16 line; emulated bf16 is ~20× slower).
bench-bf16: setup
	$(BIN) collect --task hopper --level random --size 1000000 --seed 0
	@for p in fp32 bf16; do \
	  $(PY) bench/peer_pytorch.py --real-suite $(REAL) --threads 1 --compile --algos darl $$([ $$p = bf16 ] && echo --bf16) \
	    > results/bench-bf16-peer-compiled-$$p.json && \
	  $(BIN) bench --case real --dataset $(REAL) --threads 1 --precision $$p --peer-compiled results/bench-bf16-peer-compiled-$$p.json \
	    --out results/bench-bf16-$$p.md > /dev/null || exit 1; \
	done
	@{ echo "# darl bench: bf16 against fp32, one thread"; echo; echo "Written by \`make bench-bf16\` (the peer: torch.compile, forward passes under bf16 autocast in the bf16 table)."; echo; \
	  echo "### fp32"; echo; cat results/bench-bf16-fp32.md; echo; echo "### bf16"; echo; cat results/bench-bf16-bf16.md; } > results/bench-bf16.md
