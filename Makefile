# egogeom: `make demo` runs the main job, `make test` the fast test suite (`make test-all`: with the
# slow tests, as CI runs it). All create .venv when missing.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# torch and torchvision are pinned to the releases available as local wheels on the build machines;
# torchvision needs the matching torch.
TORCH_PINS := torch==2.14.1 torchvision==0.29.1
DEMO_OUT ?= outputs/demo
PYTEST_ARGS ?= -n 2

.PHONY: demo test test-all install bench lint clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(TORCH_PINS)
	$(PY) -m pip install --quiet -e ".[all]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(PY) examples/demo.py --out $(DEMO_OUT)

# the tests without the slow ones (compiled kernels cold, the examples end to end, ...)
test: $(STAMP)
	$(PY) -m pytest $(PYTEST_ARGS) -m "not slow"

# every test (CI)
test-all: $(STAMP)
	$(PY) -m pytest $(PYTEST_ARGS)

bench: $(STAMP)
	$(PY) benchmarks/bench_cameras.py
	$(PY) benchmarks/bench_metrics.py
	$(PY) benchmarks/bench_io.py

lint: $(STAMP)
	$(PY) -m ruff check egogeom egogeom_models tests examples benchmarks
	$(PY) -m ruff format --check egogeom egogeom_models tests examples benchmarks
	$(PY) -m mypy egogeom egogeom_models

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache .hypothesis .mypy_cache
