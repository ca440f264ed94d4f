# Two commands do all the set-up on a fresh machine:
#   make demo   create .venv, install nbdi, run the main job on built-in data
#   make test   create .venv, install nbdi with test tools, run the test suite
VENV   ?= .venv
PYTHON ?= python3
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.nbdi-installed

.PHONY: install demo test fuzz lint bench clean figures novelty-figures

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	# torch first, pinned: its CPU wheel is on local disk; unpinned it would pull a CUDA build
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

# the tests also run the Ray backend (tests/test_scale_out.py), which the default install leaves out
TEST_STAMP := $(VENV)/.nbdi-test-installed
$(TEST_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e ".[dev,ray]"
	touch $(TEST_STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(VENV)/bin/nbdi demo --out runs/demo

# the JUnit report keeps the suite's wall time for `make bench`'s target line. Two pytest-xdist
# workers, one test file each at a time (a file's module fixtures, e.g. the local Ray instance, are
# built once) and one torch thread each (tests/conftest.py): the subprocess-heavy tests leave a
# core idle while they start up, so two workers fill it (measured: 514 s against 630 s serially)
test: $(TEST_STAMP)
	mkdir -p runs
	MPLBACKEND=Agg $(PY) -m pytest -n 2 --dist loadfile --durations=15 --junitxml=runs/test-report.xml

# the property-based bad-input suite at depth (tests/test_fuzz_inputs.py; the suite runs 40 + 8 examples)
fuzz: $(TEST_STAMP)
	NBDI_FUZZ_EXAMPLES=2000 MPLBACKEND=Agg $(PY) -m pytest tests/test_fuzz_inputs.py --hypothesis-show-statistics

# ruff: pycodestyle, pyflakes, import order, bugbear (config in pyproject.toml)
lint: $(STAMP)
	$(VENV)/bin/ruff check nbdi tests benchmarks docs

# every benchmark, then one line per target: `target NAME measured X required Y ok|short`
bench: $(STAMP)
	$(PY) -m pip install --quiet -e ".[bench]"
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) runs .pytest_cache

# regenerate docs/figures/*.png (grid study and mazes; about a minute)
figures: $(STAMP)
	MPLBACKEND=Agg $(VENV)/bin/nbdi study grid
	MPLBACKEND=Agg $(VENV)/bin/nbdi study maze-figures

# regenerate docs/figures/novelty_*.png (two ICM fits; about 20 minutes)
novelty-figures: $(STAMP)
	MPLBACKEND=Agg $(VENV)/bin/nbdi study novelty-figures
