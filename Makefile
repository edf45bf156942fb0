# Two set-up commands on a fresh machine: `make demo` (the main job) and `make test`.
# Both create the virtual environment and install what they need.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV   ?= .venv
PY      = $(VENV)/bin/python
PIP     = $(PY) -m pip
STAMP   = $(VENV)/.installed-$(shell cat pyproject.toml constraints/torch-cpu.txt | cksum | cut -d' ' -f1)
# torch (CPU build) and torchvision pinned for every install: otherwise pip may pick a
# torchvision that pulls a newer, CUDA torch (several GB).
CONSTRAINTS = constraints/torch-cpu.txt
OUT    ?= out
# One BLAS thread: on small shared machines OpenBLAS's threads spin against each other.
export OPENBLAS_NUM_THREADS ?= 1

RLLIB_VENV  ?= .venv-rllib
RLLIB_PY     = $(RLLIB_VENV)/bin/python
RLLIB_STAMP  = $(RLLIB_VENV)/.installed-$(shell cat pyproject.toml constraints/torch-cpu.txt | cksum | cut -d' ' -f1)

CORE_VENV ?= .venv-core
# Test files that need nothing but the core (numpy, scipy) plus pytest and hypothesis.
CORE_TESTS = tests/test_core_imports.py $(shell grep -L -E \
	"cplx_marl\.(envs|baselines|training|studies)|gymnasium|pettingzoo|matplotlib|torch|stable_baselines3|\bray\b" \
	tests/test_*.py)

.PHONY: demo test test-core test-rllib test-no-extras install bench bench-benchmarl bench-rllib lint clean

$(STAMP): pyproject.toml $(CONSTRAINTS)
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	# CPU build of torch first: a bare `torch` requirement can pull a multi-GB CUDA build.
	$(PIP) install --quiet torch==2.13.0
	$(PIP) install --quiet -c $(CONSTRAINTS) -e ".[plot,rl,train,bench,dev,benchmarl]"
	rm -f $(VENV)/.installed-*
	touch $@

# ray[rllib] pins gymnasium==1.2.2, so RLlib and TorchRL get their own venv; the main one
# keeps the newest gymnasium. CPU torch first here too.
$(RLLIB_STAMP): pyproject.toml $(CONSTRAINTS)
	$(PYTHON) -m venv $(RLLIB_VENV)
	$(RLLIB_PY) -m pip install --quiet --upgrade pip
	$(RLLIB_PY) -m pip install --quiet torch==2.13.0
	$(RLLIB_PY) -m pip install --quiet -c $(CONSTRAINTS) -e ".[plot,rl,train,dev,rllib,torchrl]"
	rm -f $(RLLIB_VENV)/.installed-*
	touch $@

install: $(STAMP)

demo: $(STAMP)
	mkdir -p $(OUT)
	$(VENV)/bin/cplx-marl simulate paper_2d --follower-law ff1 --out $(OUT) --json > $(OUT)/paper_2d_ff1.json
	$(VENV)/bin/cplx-marl simulate paper_2d --follower-law ff3 --out $(OUT) --json > $(OUT)/paper_2d_ff3.json
	$(VENV)/bin/cplx-marl simulate paper_3d --follower-law ff1 --out $(OUT) --json > $(OUT)/paper_3d_ff1.json
	$(VENV)/bin/cplx-marl simulate paper_3d --follower-law ff3 --out $(OUT) --json > $(OUT)/paper_3d_ff3.json
	$(VENV)/bin/cplx-marl orientation | tee $(OUT)/orientation.txt
	$(VENV)/bin/cplx-marl compare-laws --out $(OUT)/compare-laws
	$(VENV)/bin/cplx-marl compare --models models --out $(OUT)/compare
	$(VENV)/bin/cplx-marl render scripted --env-from models/passage_commander --out $(OUT)/passage_scripted.gif
	$(VENV)/bin/cplx-marl render models/passage_commander --out $(OUT)/passage_commander.gif
	$(PY) -c "import json,glob; [print(f, {k: json.load(open(f))[k] for k in ('final_leader_error','final_follower_error','max_follower_error_last_30pct','min_pairwise_distance')}) for f in sorted(glob.glob('$(OUT)/*.json'))]"
	@echo "figures, trajectories and summaries are in $(OUT)/"

# The whole suite in the main venv (RLlib/TorchRL tests skip there), then the RLlib and
# TorchRL tests and the env API tests again on gymnasium 1.2 in .venv-rllib.
test: lint test-no-extras test-core test-rllib

test-core: $(STAMP)
	$(PY) -m pytest -q

# `pip install .` with no extras is a numpy/scipy control library: a fresh venv, a regular
# (non-editable) install, and the core tests run by the venv's pytest (not `python -m
# pytest`, which would put the source folder first on sys.path and shadow the install).
test-no-extras:
	rm -rf $(CORE_VENV)
	$(PYTHON) -m venv $(CORE_VENV)
	$(CORE_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(CORE_VENV)/bin/python -m pip install --quiet . pytest hypothesis
	cd $(CORE_VENV) && bin/python -c "import sys, cplx_marl; assert 'site-packages' in cplx_marl.__file__; \
		bad = {'matplotlib', 'gymnasium', 'torch'} & set(sys.modules); assert not bad, bad; \
		cplx_marl.simulate(cplx_marl.load_scenario('paper_2d')); print('no-extras install:', cplx_marl.__file__)"
	$(CORE_VENV)/bin/pytest -q -p no:cacheprovider $(CORE_TESTS)

test-rllib: $(RLLIB_STAMP)
	OMP_NUM_THREADS=1 $(RLLIB_PY) -m pytest -q \
		tests/test_rllib.py tests/test_torchrl.py tests/test_torchrl_batched.py \
		tests/test_env_api.py tests/test_docs_snippets.py

bench-rllib: $(RLLIB_STAMP)
	$(RLLIB_PY) benchmarks/bench_rllib.py

bench: $(STAMP)
	$(PY) benchmarks/bench_core.py

bench-benchmarl: $(STAMP)
	$(VENV)/bin/cplx-marl bench --benchmarl

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean:
	rm -rf $(VENV) $(RLLIB_VENV) $(CORE_VENV) $(OUT) build dist *.egg-info
