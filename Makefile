# make demo : build .venv from nothing and run the main job
# make test : build .venv from nothing and run the test suite
# make bench: speed benchmarks (JSON on stdout)
# make marl-experiments: the MARL training experiments (hours on 2 cores, resumable; docs/marl.md), then docs/results/marl.md
# make scaling: the scaling study, 4 to 128 UAVs (policies, records, docs/results/scaling.md; resumable; docs/usage.md)
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DEV    := $(VENV)/.installed-dev

FAMILIES := paper dense_gts sparse_wide deep_urban swarm no_ris fixed_antenna
comma := ,
empty :=
space := $(empty) $(empty)
FAMILY_LIST := $(subst $(space),$(comma),$(FAMILIES))
# one sweep over every family (one queue, one progress bar)
VALIDATION_DIR := results/validation
REVERSAL_DIR := out/reversal

.PHONY: demo test bench results validation reversal-check retrain mappo-policies marl-experiments clean

# what the main job needs (make demo), torch pinned, in one pip call (one resolve); the dev extras (BenchMARL, Ray,
# the test tools) only for make test and the sweeps. pip's own output goes to .venv/pip.log, shown only if an
# install fails.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip > $(VENV)/pip.log 2>&1 || { cat $(VENV)/pip.log; exit 1; }
	$(PY) -m pip install --quiet torch==2.13.0 -e '.[torchrl]' >> $(VENV)/pip.log 2>&1 || { cat $(VENV)/pip.log; exit 1; }
	touch $(STAMP)

$(DEV): $(STAMP)
	$(PY) -m pip install --quiet -e '.[dev]' >> $(VENV)/pip.log 2>&1 || { cat $(VENV)/pip.log; exit 1; }
	touch $(DEV)

# resumable: records of another commit (or none) are dropped first, those of this commit kept, the rest run
demo: $(STAMP)
	$(PY) -m sagin_bench.scenario list
	@$(PY) -c 'from sagin_bench.run import git_commit; from sagin_bench.results import prepare_regeneration; \
	prepare_regeneration("out/demo", git_commit(), allow_dirty=True)'
	$(PY) -m sagin_bench.run --scenario dense_gts --out out/demo

# the committed records in results/ and the tables and plots in docs/results/: every family on its test instances
# (--split test: 0-19, the first 10 for a family whose oracle needs over a minute per instance; the counts are in
# sagin_bench/scenario/splits.py alone) x seeds 0-2, quick budget, from a clean tree (the report refuses records of
# several or -dirty commits; ALLOW_DIRTY=1 to try it out anyway). Records of another commit go first, so every record
# comes from this one; an interrupted run at the same commit resumes. The best learned solver and heuristic per family
# are chosen on the validation records (make validation, results/validation), which run first. Measured 114 minutes
# on 2 cores at 8de0076 (validation 23 of them; docs/performance.md), estimated 110 (python benchmarks/results_time.py).
results: $(DEV) validation
	@$(PY) -c 'from sagin_bench.run import git_commit; from sagin_bench.results import prepare_regeneration; \
	prepare_regeneration("results", git_commit(), allow_dirty=bool("$(ALLOW_DIRTY)"))'
	$(PY) -m sagin_bench.run --scenario $(FAMILY_LIST) --split test --seeds 0-2 --jobs 2 --out results
	$(PY) -m sagin_bench.results compact results
	$(PY) -m sagin_bench.report --results results --validation $(VALIDATION_DIR) --docs docs/results --readme README.md $(if $(ALLOW_DIRTY),--allow-dirty)
	$(PY) -m sagin_bench.findings $(if $(ALLOW_DIRTY),--allow-dirty)

# the validation records in results/validation (committed like results/): the learned solvers and the heuristics on
# validation instances 100-119 x seeds 0-2 (no oracle: they are not chosen between), from which the report chooses
# each family's best learned solver and best heuristic, so the tables never choose on the instances they score.
validation: $(DEV)
	@$(PY) -c 'from sagin_bench.run import git_commit; from sagin_bench.results import prepare_regeneration; \
	prepare_regeneration("$(VALIDATION_DIR)", git_commit(), allow_dirty=bool("$(ALLOW_DIRTY)"))'
	$(PY) -m sagin_bench.run --scenario $(FAMILY_LIST) --split validation --solver-families marl,heuristic --seeds 0-2 --jobs 2 --traces none --out $(VALIDATION_DIR)
	$(PY) -m sagin_bench.results compact $(VALIDATION_DIR)

# do the verdicts of the tables hold on fresh instances? paper and dense_gts on instances 20-39 (of no set; each
# family's representatives, seeds 0-2) into out/reversal (not committed), then how many of the committed records'
# paired verdicts change there (sagin_bench/reversal.py). About 17 minutes on 2 cores, nearly all nlp_oracle.
reversal-check: $(DEV)
	$(PY) -m sagin_bench.reversal --run --jobs 2 --results results --validation $(VALIDATION_DIR) --check $(REVERSAL_DIR) --json $(REVERSAL_DIR)/reversal.json

# the committed MARL family policies in agents/checkpoints (six methods x seven families, fresh training instances >= 1000),
# two trainings at a time
retrain: $(DEV)
	$(PY) -m agents.retrain --jobs 2 --write-committed

# the committed TorchRL MAPPO policies in agents/checkpoints/mappo (python -m agents.mappo_train, one family at a
# time, its default recipe: MAPPO-Lagrangian, validated C2 first and stopped by --patience; at most MAPPO_STEPS
# env-steps each on the training instances 1000, 1001, ...). Each new policy then meets the one committed before on
# validation instances 105-114 (python -m agents.incumbent); the better stays, the choice goes to choices.csv.
MAPPO_STEPS ?= 240000
MAPPO_DIR := agents/checkpoints/mappo
mappo-policies: $(DEV)
	mkdir -p out/mappo/incumbents
	for f in $(FAMILIES); do \
	  if [ -f $(MAPPO_DIR)/$$f.pt ]; then cp $(MAPPO_DIR)/$$f.pt $(MAPPO_DIR)/$$f.json out/mappo/incumbents/; fi; \
	  OMP_NUM_THREADS=1 nice -n 10 $(PY) -m agents.mappo_train --family $$f --steps $(MAPPO_STEPS) --seed 0 \
	    --quiet --write-committed || exit 1; \
	  if [ -f out/mappo/incumbents/$$f.pt ]; then $(PY) -m agents.incumbent --family $$f --method mappo \
	    --incumbent out/mappo/incumbents/$$f.pt --candidate $(MAPPO_DIR)/$$f.pt --write-committed || exit 1; fi; \
	done

# issue 5's experiments (agents/experiment.py, docs/marl.md): 72 training jobs, 2 at a time; rerun to resume
marl-experiments: $(DEV)
	$(PY) -m agents.experiment run --out results/marl --jobs 2
	$(PY) -m agents.experiment report --out results/marl --docs docs/results
	$(PY) -m sagin_bench.findings $(if $(ALLOW_DIRTY),--allow-dirty)

# issue 27's scaling study (docs/usage.md): one neurcomm policy per size J = 4 ... 128 (agents/checkpoints/scale_jJ__*,
# fresh training instances), the records of every size in results/scaling (test instances 0-5, quick budget),
# then docs/results/scaling.md. Records of another commit go first; a rerun at the same commit resumes (its policies
# of the same configuration kept). SCALING_FLAGS adds flags of python -m agents.scaling, e.g.
# SCALING_FLAGS='--executor ray' with RAY_ADDRESS naming a cluster (ray start --head; ray start --address on the rest).
.PHONY: scaling
scaling: $(DEV)
	@$(PY) -c 'from sagin_bench.run import git_commit; from sagin_bench.results import prepare_regeneration; \
	prepare_regeneration("results/scaling", git_commit(), allow_dirty=bool("$(ALLOW_DIRTY)"))'
	$(PY) -m agents.scaling --out results/scaling --write-committed $(SCALING_FLAGS)
	$(PY) -m sagin_bench.results compact results/scaling
	$(PY) -m sagin_bench.scaling_report --results results/scaling --docs docs/results $(if $(ALLOW_DIRTY),--allow-dirty)
	$(PY) -m sagin_bench.findings $(if $(ALLOW_DIRTY),--allow-dirty)

# the suite in parallel on the usable cores (pytest-xdist), the 20 slowest tests listed at the end; loadgroup keeps
# each family's every-solver tests in one worker, which solves their plans once (tests/conftest.py)
test: $(DEV)
	$(PY) -m pytest -n auto --dist loadgroup --durations=20

bench: $(DEV)
	$(PY) benchmarks/evaluate_speed.py --json
	$(PY) benchmarks/env_throughput.py --json
	$(PY) benchmarks/train_throughput.py --json
	$(PY) benchmarks/bound_speed.py --json
	$(PY) benchmarks/oracle_speed.py --json

clean:
	rm -rf $(VENV) out
