# Set-up from nothing: `make demo` runs the main job, `make test` runs the test suite.
# Both create the virtual environment in .venv on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint docs bench headline clean-venv firmware soak hil

$(STAMP): pyproject.toml scripts/install.sh
	PYTHON=$(PYTHON) VENV=$(VENV) bash scripts/install.sh
	touch $(STAMP)

# The main job on a short budget: train a small PPO policy, compare it with the feedforward
# schedule on the held-out scenarios, print the table; TensorBoard logs in runs/demo/train/tb.
# It needs 2 cores (torch_threads 2, compare --jobs 2): DEMO_IDLE_S on 2 idle cores, after the
# install. On a shared machine it takes longer in proportion to the load, so it says what to
# expect before it starts (from /proc/loadavg; 11.6 min was measured once with 8 other jobs on
# 2 cores) and how long it took when it ends.
DEMO_IDLE_S := 45
demo: $(STAMP)
	rm -rf runs/demo
	@mkdir -p runs/demo && date +%s > runs/demo/started
	@if [ -r /proc/loadavg ]; then awk -v idle=$(DEMO_IDLE_S) -v cores="$$(nproc)" '{ \
		f = ($$1 + 2) / cores; if (f < 1) f = 1; \
		printf "make demo: %d s on 2 idle cores; the load average is %.1f on %d cores now, so expect about %.0f s\n", \
		idle, $$1, cores, idle * f }' /proc/loadavg; fi
	$(BIN)/ankle train --config configs/train/demo.yaml --out runs/demo/train
	$(BIN)/ankle compare --controllers feedforward,feedforward:sensed,rule-based,policy:runs/demo/train/best \
		--scenarios held-out --out runs/demo/compare --tensorboard runs/demo/train/tb/compare
	@echo "make demo: done in $$(( $$(date +%s) - $$(cat runs/demo/started) )) s (training and comparison)"

# The headline result: five training seeds of configs/train/headline.yaml (behaviour cloning
# of the oracle, critic warm-up, a PPO fine-tune of 12.6 M steps), then every baseline, the oracle and the five
# bundles (as seeds of one method) on nominal, randomised and held-out. Units of the comparison
# and the oracle's pretraining plans are cached, so a rerun redoes only what changed. The
# comparison runs under the configuration the policies were trained under (seed 0's
# config.yaml, which `ankle train` resolves from headline.yaml: the observation the bundles
# need is set there alone); the oracle's budget is the comparison's own.
ORACLE_BUDGET := --set controllers.oracle.generations=100 --set controllers.oracle.polish=false
headline: $(STAMP)
	$(BIN)/ankle train --config configs/train/headline.yaml --seeds 0-4 --out runs/headline/train
	$(BIN)/ankle compare --controllers 'feedforward,feedforward:sensed,rule-based,fixed:135,oracle,policy:runs/headline/train/seed-*/best' \
		--scenarios nominal,randomised,held-out --config runs/headline/train/seed-0/config.yaml \
		$(ORACLE_BUDGET) --cache runs/headline/compare-cache \
		--out runs/headline/compare --tensorboard runs/headline/tb-compare

# The whole suite: everything but the wall-clock tests on two workers (one per core), then
# those alone (tests/conftest.py, REALTIME_FILES).
test: $(STAMP)
	$(BIN)/python -m pytest -n 2 --dist loadfile -m "not realtime"
	$(BIN)/python -m pytest -m realtime

lint: $(STAMP)
	$(BIN)/ruff check .

# The documentation site (mkdocs.yml, docs/) into build/site; --strict: a broken link or a page
# missing from disk fails. The result tables must match their results files first.
docs: $(STAMP)
	$(BIN)/python scripts/results_tables.py --check
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet

bench: $(STAMP)
	$(BIN)/ankle bench dynamics
	$(BIN)/ankle bench env
	$(BIN)/ankle bench sensing
	$(BIN)/ankle bench train
	$(BIN)/ankle bench deploy

# The Uno firmware (servo receiver, sensor streamer; .elf/.hex) and the simavr harness that runs
# it, in build/firmware/ (needs gcc-avr, avr-libc, arduino-core-avr, libsimavr-dev).
firmware:
	$(MAKE) -C hardware/firmware BUILD=$(CURDIR)/build/firmware

# The whole prototype in the loop for HIL_S seconds of walking: both firmwares in simavr under
# `ankle deploy`, against the Python boards and `ankle simulate` on the same walk, and the
# frame-to-pulse latency (docs/hardware-in-the-loop.md); in runs/hil.
# SCHED_FIFO 10 keeps the boards in real time on a busy machine (docs say why it matters).
HIL_S ?= 30
hil: $(STAMP) firmware
	$(BIN)/python -m ankle.hil_report --duration $(HIL_S) --realtime-priority 10 --out runs/hil

# The decoders' seeded soak: 1 M segments of damaged streams through the Python and C++ framed
# decoders and the AnySkin reader (a few minutes); the suite runs a small version.
soak: $(STAMP)
	$(BIN)/python -m hardware.soak --segments 1000000 --seed 2026

clean-venv:
	rm -rf $(VENV)
