# make demo : build .venv from nothing and run the main job
# make test : build .venv from nothing and run the test suite
# make bench: speed benchmarks (JSON on stdout)
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m sagin_bench.scenario list
	$(PY) -m sagin_bench.scenario show dense_gts --instance 0
	mkdir -p out
	$(PY) examples/write_plan.py --scenario dense_gts --instance 0 --out out/example_plan.json
	$(PY) -m sagin_bench.evaluate --scenario dense_gts --instance 0 --plan out/example_plan.json

test: $(STAMP)
	$(PY) -m pytest

bench: $(STAMP)
	$(PY) benchmarks/evaluate_speed.py --json
	$(PY) benchmarks/env_throughput.py --json

clean:
	rm -rf $(VENV) out
