# make demo : build .venv from nothing and run the main job
# make test : build .venv from nothing and run the test suite
# make bench: speed benchmarks (JSON on stdout)
# make marl-experiments: the MARL training experiments (hours on 2 cores, resumable; docs/marl.md), then docs/results/marl.md
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

FAMILIES := paper dense_gts sparse_wide deep_urban swarm no_ris fixed_antenna

.PHONY: demo test bench results retrain mappo-policies marl-experiments clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

# resumable: records of another commit (or none) are dropped first, those of this commit kept, the rest run
demo: $(STAMP)
	$(PY) -m sagin_bench.scenario list
	@$(PY) -c 'from sagin_bench.run import git_commit; from sagin_bench.results import prepare_regeneration; \
	prepare_regeneration("out/demo", git_commit(), allow_dirty=True)'
	$(PY) -m sagin_bench.run --scenario dense_gts --out out/demo

# the committed records in results/ and the tables and plots in docs/results/: every family, instances 0-4 x seeds
# 0-2, quick budget, from a clean tree (the report refuses records of several or -dirty commits; ALLOW_DIRTY=1 to
# try it out anyway). Records of another commit go first, so every record comes from this one; an interrupted run at
# the same commit resumes. 43 minutes on 2 cores with the greedy twins (measured 2026-12-15 at commit 8483846, partly
# beside other work; swarm 15 of them).
results: $(STAMP)
	@$(PY) -c 'from sagin_bench.run import git_commit; from sagin_bench.results import prepare_regeneration; \
	prepare_regeneration("results", git_commit(), allow_dirty=bool("$(ALLOW_DIRTY)"))'
	for f in $(FAMILIES); do $(PY) -m sagin_bench.run --scenario $$f --instances 0-4 --seeds 0-2 --jobs 2 --out results || exit 1; done
	$(PY) -m sagin_bench.report --results results --docs docs/results --readme README.md $(if $(ALLOW_DIRTY),--allow-dirty)

# the committed MARL family policies in agents/checkpoints (six methods x seven families, fresh training instances >= 1000),
# two trainings at a time
retrain: $(STAMP)
	$(PY) -m agents.retrain --jobs 2 --write-committed

# the committed TorchRL MAPPO policies in agents/checkpoints/mappo (python -m agents.mappo_train, one family at a
# time, its default recipe; MAPPO_STEPS env-steps each on the training instances 1000, 1001, ...: about 51 min for
# all seven on one loaded core, docs/marl.md)
MAPPO_STEPS ?= 300000
mappo-policies: $(STAMP)
	for f in $(FAMILIES); do OMP_NUM_THREADS=1 nice -n 10 $(PY) -m agents.mappo_train --family $$f --steps $(MAPPO_STEPS) --seed 0 --quiet --write-committed || exit 1; done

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
