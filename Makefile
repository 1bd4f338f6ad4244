# The README's two commands: `make demo` and `make test`. Both set up .venv/ first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
WARM   := $(VENV)/.warm
# the files with numba kernels: a change recompiles them once, here, not in a user's first mission
KERNEL_SRC := $(shell grep -rl --include='*.py' njit shared services 2>/dev/null)
DEMO_OUT ?= out/demo

.PHONY: setup demo test test-heavy bench golden clean

setup: $(STAMP) $(WARM)

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python 3.11+ is required")'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,bench]'
	touch $(STAMP)

$(WARM): $(STAMP) $(KERNEL_SRC)
	$(BIN)/agpf warm > /dev/null
	touch $(WARM)

demo: setup
	mkdir -p $(DEMO_OUT)
	$(BIN)/agpf up --scenario map3 --record $(DEMO_OUT)/mission_map3.mcap > $(DEMO_OUT)/mission_map3.json
	$(BIN)/agpf plot $(DEMO_OUT)/mission_map3.mcap --out $(DEMO_OUT)/mission_map3.png > /dev/null
	$(BIN)/agpf report --out $(DEMO_OUT) > /dev/null
	for w in map3 map4 dyn1 dyn2 gate fenced rooftop; do \
	  $(BIN)/agpf sim --world $$w --plot $(DEMO_OUT)/sim_$$w.png --out $(DEMO_OUT)/sim_$$w.json > /dev/null || exit 1; \
	done
	$(BIN)/agpf sim --world dyn1 --planner apf --plot $(DEMO_OUT)/sim_dyn1_apf.png > /dev/null || true  # APF collides, as in the paper
	@echo "the mission (five processes over Zenoh, MAVLink vehicle): $(DEMO_OUT)/mission_map3.mcap, .png, .json"
	@echo "figures and results in $(DEMO_OUT)/"

# the simulated-time tests on every core, then the ones on the wall clock (the `serial` mark) one at a time
test: setup
	$(BIN)/python -m pytest -q -n auto -m "not slow and not serial"
	$(BIN)/python -m pytest -q -m "serial and not slow"

test-heavy: setup
	$(BIN)/python -m pytest -q -n auto -m "slow and not serial"
	$(BIN)/python -m pytest -q -m "slow and serial"

# every benchmark; each result, with its table and a stamp (commit, machine, date), goes to docs/results/
RESULTS ?= docs/results
bench: setup
	$(BIN)/agpf bench global --results $(RESULTS)
	$(BIN)/agpf bench 3d --seed 0 --results $(RESULTS)
	$(BIN)/agpf bench local --results $(RESULTS)
	$(BIN)/agpf bench pipeline --results $(RESULTS)
	$(BIN)/agpf bench messages --results $(RESULTS)
	$(BIN)/agpf bench scenarios --n 50 --results $(RESULTS)
	$(BIN)/agpf bench scenarios --kind blocked --n 50 --results $(RESULTS)
	$(BIN)/agpf bench scenarios --suite movers --n 50 --seed 0 --results $(RESULTS)
	$(BIN)/agpf bench scenarios --suite movers --n 50 --seed 0 --set local.cruise_mps=3 --results $(RESULTS)
	$(BIN)/agpf bench scenarios --suite 3d --n 200 --seed 0 --results $(RESULTS)
	$(BIN)/agpf bench scenarios --suite 3d --n 200 --seed 0 --set noise=realistic --results $(RESULTS)
	$(BIN)/agpf bench scenarios --suite 3d --n 200 --seed 0 --set global.dims=3 --no-baseline --results $(RESULTS)
	$(BIN)/agpf bench scenarios --suite 3d --n 200 --seed 0 --set global.dims=3 --set noise=realistic --no-baseline --results $(RESULTS)
	$(BIN)/agpf bench scenarios --suite 3d --n 200 --seed 0 --set global.dims=2 --no-baseline --results $(RESULTS)
	$(BIN)/agpf bench scenarios --suite heights --n 200 --seed 0 --no-baseline --results $(RESULTS)
	$(BIN)/agpf bench scenarios --suite heights --n 200 --seed 0 --set noise=realistic --no-baseline --results $(RESULTS)
	$(BIN)/agpf bench scenarios --suite terrain --n 100 --seed 0 --no-baseline --results $(RESULTS)
	$(BIN)/agpf bench scenarios --suite terrain --n 100 --seed 0 --set noise=realistic --no-baseline --results $(RESULTS)
	$(BIN)/agpf bench replan --results $(RESULTS)
	$(BIN)/agpf bench speed --n 50 --results $(RESULTS)
	$(BIN)/agpf bench perception --n 20 --results $(RESULTS)
	$(BIN)/agpf bench view --results $(RESULTS)
	$(BIN)/agpf bench fleet --results $(RESULTS)
	$(BIN)/agpf bench fleet --fleet-suite --n 20 --results $(RESULTS)

# Refresh the golden recordings of tests/replay/test_replay.py ON PURPOSE, after a change that is meant to alter the
# planners' outputs (then commit them with a message that says what changed and why).
GOLDEN_PORT ?= 17431
golden: setup
	mkdir -p out/golden tests/data
	$(BIN)/agpf up --scenario map3 --rate 5 --listen tcp/127.0.0.1:$(GOLDEN_PORT) --record out/golden/map3.mcap > out/golden/map3.json
	$(BIN)/agpf export out/golden/map3.mcap --until 16 --out tests/data/golden_map3.mcap > /dev/null
	$(BIN)/agpf up --scenario dyn1 --rate 5 --listen tcp/127.0.0.1:$(GOLDEN_PORT) --record out/golden/dyn1.mcap > out/golden/dyn1.json
	$(BIN)/agpf export out/golden/dyn1.mcap --until 17 --out tests/data/golden_dyn1.mcap > /dev/null
	for f in tests/data/golden_*.mcap; do \
	  $(BIN)/agpf replay $$f --check > /dev/null && $(BIN)/agpf replay $$f --check --service planner_global > /dev/null || exit 1; \
	done
	ls -l tests/data/golden_*.mcap

clean:
	rm -rf $(VENV) out build *.egg-info .pytest_cache
