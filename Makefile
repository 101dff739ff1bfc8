# make demo: the main job (the paper's comparison, written to results/), then make readme
# make readme: README.md's and docs/results.md's results from results/metrics.json
#   (tools/readme_results.py; the metrics copied to docs/results/), then every figure the
#   pages quote from its results file under docs/results/ (tools/doc_figures.py)
# make test: the whole pytest suite, on TEST_WORKERS pytest-xdist workers (default 2: the
#   machine's cores; 0 runs it in this process alone), each test module on one worker
#   (--dist loadscope: a module's fixtures are made once)
# make sweep: the robustness grid config/sweep.yaml on a LocalCluster, written to sweep/
# make tune: every law tuned with the same budget (config/tune.yaml, Optuna on a LocalCluster),
#   judged on held-out cells: tune/ (study.db, report.md) and the gains in config/tuned/
# make mutation: the mutation score of the mathematical cores against `pytest -m core`
#   (tools/mutation.py, mutmut; slow, not part of CI), recorded in docs/results/mutation_report.md
# Each creates .venv from the pinned requirements.txt on first use.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

# DDS traffic stays on this machine, on a domain of our own (DEVELOPERS.md); tests pick
# their own domain ids per test on top of this.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 57

.PHONY: demo readme test bench sweep tune mutation venv clean

venv: $(STAMP)

$(STAMP): requirements.txt pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade "pip==26.3"
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

demo: $(STAMP)
	$(VENV)/bin/tripod-demo
	$(PY) tools/readme_results.py --from results/metrics.json
	$(PY) tools/doc_figures.py

readme: $(STAMP)
	$(PY) tools/readme_results.py --from results/metrics.json
	$(PY) tools/doc_figures.py

# SWEEP_WORKERS: LocalCluster worker processes (default: one per CPU)
sweep: $(STAMP)
	$(VENV)/bin/tripod-sweep config/sweep.yaml --out sweep $(if $(SWEEP_WORKERS),--workers $(SWEEP_WORKERS))

# TUNE_WORKERS: LocalCluster worker processes (default: one per CPU); TUNE_TRIALS: trials per
# law (default: the plan's 30). Interrupted, the same command resumes.
tune: $(STAMP)
	$(VENV)/bin/tripod-tune config/tune.yaml --out tune --tuned-dir config/tuned $(if $(TUNE_WORKERS),--workers $(TUNE_WORKERS)) $(if $(TUNE_TRIALS),--trials $(TUNE_TRIALS))

TEST_WORKERS ?= 2
test: $(STAMP)
	$(PY) -m pytest -n $(TEST_WORKERS) --dist loadscope tests

# MUTATION_WORKERS: mutants tested at once (default 2); MODULES: a subset, e.g. tripod_estimator.ukf
# (their rows of docs/results/mutation_report.md are replaced, the others kept)
mutation: $(STAMP)
	$(PY) tools/mutation.py --write-results $(if $(MUTATION_WORKERS),--workers $(MUTATION_WORKERS)) $(MODULES)

bench: $(STAMP)
	for b in bench/*.py; do $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) build install log results sweep tune
