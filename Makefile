# make demo : build .venv from nothing and run the main job
# make test : build .venv from nothing and run the test suite
# make bench: speed benchmarks (JSON on stdout)
# make marl-experiments: the MARL training experiments (hours on 2 cores, resumable; docs/marl.md), then docs/results/marl.md
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

FAMILIES := paper dense_gts sparse_wide deep_urban swarm no_ris fixed_antenna

.PHONY: demo test bench results retrain marl-experiments clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m sagin_bench.scenario list
	rm -rf out/demo
	$(PY) -m sagin_bench.run --scenario dense_gts --jobs 2 --out out/demo

# the committed records in results/ and the tables and plots in docs/results/ (quick budget, a few instances)
results: $(STAMP)
	for f in $(FAMILIES); do $(PY) -m sagin_bench.run --scenario $$f --instances 0-2 --seeds 0-1 --jobs 2 --out results || exit 1; done
	$(PY) -m sagin_bench.report --results results --docs docs/results

# the committed MARL family policies in agents/checkpoints (six methods x seven families, fresh training instances >= 1000)
retrain: $(STAMP)
	$(PY) -m agents.retrain

# issue 5's experiments (agents/experiment.py, docs/marl.md): 72 training jobs, 2 at a time; rerun to resume
marl-experiments: $(STAMP)
	$(PY) -m agents.experiment run --out results/marl --jobs 2
	$(PY) -m agents.experiment report --out results/marl --docs docs/results

test: $(STAMP)
	$(PY) -m pytest

bench: $(STAMP)
	$(PY) benchmarks/evaluate_speed.py --json
	$(PY) benchmarks/env_throughput.py --json
	$(PY) benchmarks/train_throughput.py --json
	$(PY) benchmarks/oracle_speed.py --json

clean:
	rm -rf $(VENV) out
