# vtr: every target creates/uses the local virtual environment .venv and installs what it needs.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    := demo_out
EXP1   := sample_data/exp1-side-slope.toml
EXP2   := sample_data/exp2-valley-speed.toml

.PHONY: demo demo-truth demo-exp2 samples test test-all bench setup-times hostile-table lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[dev]'
	touch $(STAMP)

# Experiment 1 of the paper with vision: record the teach pass's stereo log in the simulator,
# teach a map from it (VO, keyframes), 6 repeat trials with every step relocalized against the
# keyframes and ILC learning from the vision errors, report (figures + table).
demo: $(STAMP)
	mkdir -p $(OUT)
	$(BIN)/vtr sim record $(EXP1) --pass teach --out $(OUT)/exp1-teach.mcap --rate 5 \
	  --compressed jpeg --force
	$(BIN)/vtr teach $(OUT)/exp1-teach.mcap --map $(OUT)/exp1-vision-map --force
	for t in 1 2 3 4 5 6; do \
	  $(BIN)/vtr repeat --sim $(EXP1) --map $(OUT)/exp1-vision-map --trial $$t --force --json \
	    > $(OUT)/exp1-vision-trial-$$t.json || exit $$?; \
	done
	$(BIN)/vtr report --map $(OUT)/exp1-vision-map --out $(OUT)/exp1-vision-report --force

# Experiment 1 with the simulator's truth (plus noise) as localization: seconds, not minutes.
demo-truth: $(STAMP)
	$(BIN)/vtr teach --sim $(EXP1) --map $(OUT)/exp1-map --force
	for t in 1 2 3 4 5 6; do \
	  $(BIN)/vtr repeat --sim $(EXP1) --map $(OUT)/exp1-map --trial $$t --force --json \
	    > $(OUT)/exp1-trial-$$t.json || exit $$?; \
	done
	$(BIN)/vtr report --map $(OUT)/exp1-map --out $(OUT)/exp1-report --force

# Experiment 2: speed raised 0.35 -> 1.0 m/s over 10 trials, and 1.0 m/s without ILC.
demo-exp2: $(STAMP)
	$(BIN)/vtr teach --sim $(EXP2) --map $(OUT)/exp2-map --force
	for t in 1 2 3 4 5 6 7 8 9 10; do \
	  $(BIN)/vtr repeat --sim $(EXP2) --map $(OUT)/exp2-map --trial $$t --force --json \
	    > $(OUT)/exp2-trial-$$t.json || exit $$?; \
	done
	$(BIN)/vtr report --map $(OUT)/exp2-map --out $(OUT)/exp2-report --force
	$(BIN)/vtr teach --sim $(EXP2) --map $(OUT)/exp2-no-ilc-map --force
	$(BIN)/vtr repeat --sim $(EXP2) --map $(OUT)/exp2-no-ilc-map --trial 1 --speed 1.0 --force; \
	  test $$? -eq 3  # leaves the corridor: interventions, a degraded finish

# The sample stereo logs of experiment 1 (JPEG at 1 Hz, to keep them under 10 MB each).
SAMPLE_REC := --compressed jpeg --jpeg-quality 60 --rate 1 --force
samples: $(STAMP)
	$(BIN)/vtr sim record $(EXP1) --pass teach --out sample_data/exp1-teach.mcap $(SAMPLE_REC)
	$(BIN)/vtr sim record $(EXP1) --pass repeat --trial 1 --out sample_data/exp1-repeat.mcap \
	  $(SAMPLE_REC)

# Two pytest-xdist workers (the two cores), a test file per worker at a time (--dist loadfile:
# a file's module fixtures are built once); TEST_WORKERS=0 runs in one process.
TEST_WORKERS ?= 2
XDIST := -n $(TEST_WORKERS) --dist loadfile

test: $(STAMP)
	$(BIN)/python -m pytest $(XDIST) --durations=15

# The fault-injection suite at its full counts (2,000 fuzzed logs, 90 kill points, ...).
test-all: $(STAMP)
	VTR_TEST_ALL=1 $(BIN)/python -m pytest $(XDIST)

# prints the figures and rewrites docs/benchmarks.md's blocks with them (run it on a quiet machine)
bench: $(STAMP)
	$(BIN)/python bench/bench.py --readme docs/benchmarks.md

# times the README's set-up in a fresh clone and rewrites its set-up block and learning figure
setup-times: $(STAMP)
	$(BIN)/python bench/setup_times.py --readme README.md

# runs the hostile suites and the normal runs as fresh processes and rewrites the table of
# docs/design/hostile-inputs.md (case, exit, seconds, peak MB); minutes
hostile-table: $(STAMP)
	$(BIN)/python bench/hostile_table.py

lint: $(STAMP)
	$(BIN)/ruff check vtr_cli tests bench

clean:
	rm -rf $(OUT) .pytest_cache .ruff_cache
