# armreflex: every target sets itself up on a fresh Debian 12 machine.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed

.PHONY: all install demo test formal lint bench bench-kinematic bench-decision hw-report board clean iverilog

all: test

$(STAMP): pyproject.toml
	@test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip setuptools wheel
	$(VPY) -m pip install -q torch==2.13.0
	$(VPY) -m pip install -q -e ".[dev,bench,cluster]"
	@touch $(STAMP)

install: $(STAMP)

iverilog:
	@command -v iverilog >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = "0" ]; then \
	    echo "installing Icarus Verilog from apt"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq iverilog) >/dev/null; \
	  else \
	    echo "error: Icarus Verilog (iverilog) is missing; run: sudo apt-get update && sudo apt-get install -y iverilog" >&2; exit 1; \
	  fi; }

demo: $(STAMP)
	$(VENV)/bin/armreflex demo

test: $(STAMP) iverilog
	$(VENV)/bin/ruff check .
	$(VPY) -m pytest -q -x --timeout=900 -n $${TEST_WORKERS:-2} --dist loadfile -m "not formal"

formal: $(STAMP)
	$(VPY) -m pytest -q --timeout=1200 -m formal tests/formal

bench: $(STAMP) iverilog
	$(VENV)/bin/armreflex bench --episodes $${EPISODES:-20} --workers $${WORKERS:-$$(nproc)}

bench-kinematic: $(STAMP)
	$(VPY) benchmarks/bench_kinematic.py

hw-report: $(STAMP)
	$(VENV)/bin/armreflex hw report

board: $(STAMP)
	$(VENV)/bin/armreflex hw build --board ulx3s-25f --out reports/hw/board

bench-decision: $(STAMP)
	$(VPY) benchmarks/bench_decision.py --episodes 10

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check . || true

clean:
	rm -rf $(VENV) build sim_build out .pytest_cache
