# Two commands for a newcomer: `make train` and `make test`. Both set everything up first.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
# pytest workers: one more than the cores, at most 4 (each holds a torch process of 1-2 GB). Many tests
# wait on a child (a daemon starting, a signal, a sync), so a third worker on 2 cores keeps both busy:
# 13:20 against 15:06 side by side on 2 cores. A file stays on one worker (--dist loadfile), so a
# module's fixtures (a SLURM cluster, a trained run) are built once; the wall-clock tests (marker
# `alone`) run afterwards, one at a time, with nothing beside them.
WORKERS ?= $(shell n=$$(( $$(nproc 2>/dev/null || echo 1) + 1 )); [ $$n -gt 4 ] && n=4; echo $$n)
APT_PKGS := gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev libelf-dev pkg-config make gcc libc6-dev \
            munge slurmctld slurmd slurm-client chromium

.PHONY: setup apt train test lint typecheck pytest drive docs firmware bench bench-quick checkpoint compare-shipped clean

setup: apt $(STAMP)

# Debian packages the firmware build and the simavr tests need, the single-node SLURM cluster of
# tests/test_slurm.py and the headless browser of the MLflow UI test; installed only when root and missing.
# Another apt-get (a second checkout's `make`, unattended upgrades) is waited for, up to 10 minutes.
APT_GET := apt-get -o DPkg::Lock::Timeout=600
apt:
	@missing=""; for p in $(APT_PKGS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = "0" ]; then \
	    echo "apt-get install$$missing"; \
	    $(APT_GET) update -qq && DEBIAN_FRONTEND=noninteractive $(APT_GET) install -y -qq $$missing >/dev/null; \
	  else echo "note: Debian packages missing ($$missing); the firmware, SLURM and MLflow UI tests will be skipped unless installed"; fi; \
	fi

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[dev,sweep,track,docs]"
	@touch $(STAMP)

train: setup
	$(BIN)/imitcli train

drive: setup
	$(BIN)/imitcli drive

lint: setup
	$(BIN)/ruff check imitcli tests benchmarks

typecheck: setup
	$(BIN)/mypy imitcli

pytest: setup
	$(BIN)/pytest -q -n $(WORKERS) --dist loadfile --durations=15 -m "not alone"
	$(BIN)/pytest -q -m alone

test: setup
	$(BIN)/ruff check imitcli tests benchmarks
	$(BIN)/mypy imitcli
	$(BIN)/pytest -q -n $(WORKERS) --dist loadfile --durations=15 -m "not alone"
	$(BIN)/pytest -q -m alone

# The docs site into site/; strict: a broken link, an unknown anchor or a page missing from the
# navigation fails it. The CLI and config references are generated from the code at build time.
docs: setup
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet

# The default perception shipped in the package (imitcli/checkpoints/, found before the cache): pretrain
# it (or take it from the cache) and copy it in; after a change to the pretraining recipe, then commit it.
checkpoint: setup
	$(BIN)/imitcli pretrain ship=true

# Pretrain the default perception afresh and print how far its R^2 read-outs are from the shipped one's.
compare-shipped: setup
	$(BIN)/imitcli pretrain compare_shipped=true

firmware: apt
	$(MAKE) -C firmware

bench: setup
	$(BIN)/python -m benchmarks.run

bench-quick: setup
	$(BIN)/python -m benchmarks.run --quick

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache firmware/build site
