# epn-lightning — `make help` lists the targets.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml | sha1sum | cut -c1-12)
DATASET ?= highd
ARGS ?=
CKPT ?=

.DEFAULT_GOAL := help
.PHONY: help install test test-slow test-all lint format wheel prepare train ablation eval predict export bench simulate simulate-eval simulate-counterfactual simulate-counterfactual-train clean clean-outputs

help: ## Show this help
	@grep -hE '^[a-zA-Z_-]+:.*?## ' $(MAKEFILE_LIST) | awk 'BEGIN {FS = ":.*?## "}; {printf "  \033[36m%-14s\033[0m %s\n", $$1, $$2}'
	@echo "  Variables: DATASET=highd|ngsim  ARGS='hydra overrides'  CKPT=path/to/last.ckpt"

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[dev,sim,sweep,slurm]'
	@rm -f $(VENV)/.installed-*
	@touch $(STAMP)

install: $(STAMP) ## Create .venv and install pinned dependencies (no-op when up to date)

test: install ## The default test suite: every test not marked slow (about 10 minutes on 2 cores)
	$(BIN)/python -m pytest -q -m "not slow"

test-slow: install ## The tests marked slow (sweeps, DDP, repeated or resumed runs, SUMO regeneration); CI runs them after `test`
	$(BIN)/python -m pytest -q -m slow

test-all: install ## Both: every test
	$(BIN)/python -m pytest -q

lint: install ## Lint and check formatting with ruff
	$(BIN)/ruff check src tests
	$(BIN)/ruff format --check src tests

format: install ## Format the code with ruff
	$(BIN)/ruff format src tests
	$(BIN)/ruff check --fix src tests

wheel: install ## Build the wheel (configs and sample data included) into dist/: python -m build, no network
	$(BIN)/python -m build --wheel --no-isolation --outdir dist
	rm -rf build

prepare: install ## Build the preprocessing cache: make prepare DATASET=ngsim ARGS="data.root=/data/ngsim"
	$(BIN)/epn-prepare data=$(DATASET) $(ARGS)

train: install ## Train (default model=epn): make train DATASET=highd ARGS="trainer=gpu"
	$(BIN)/epn-train data=$(DATASET) $(ARGS)

ablation: install ## Hydra multirun over the Table 4 variants and baselines, then tables
	$(BIN)/epn-train --multirun experiment=ablation data=$(DATASET) $(ARGS)

eval: install ## Evaluate a checkpoint: make eval CKPT=path/to/last.ckpt
	@test -n "$(CKPT)" || (echo "usage: make eval CKPT=path/to/checkpoint.ckpt [ARGS=...]"; exit 2)
	$(BIN)/epn-eval ckpt_path=$(CKPT) $(ARGS)

predict: install ## Predict one scene under several ego plans: make predict CKPT=path/to/last.ckpt ARGS="plans=[recorded,brake,left]"
	@test -n "$(CKPT)" || (echo "usage: make predict CKPT=path/to/checkpoint.ckpt [ARGS=...]"; exit 2)
	$(BIN)/epn-predict ckpt_path=$(CKPT) data=$(DATASET) $(ARGS)

bench: install ## Benchmarks: make bench ARGS="prepare|train|infer"
	$(BIN)/epn-bench $(or $(ARGS),all)

simulate: install ## Regenerate the bundled SIMULATED sample data with SUMO (free-flow and interaction presets)
	$(BIN)/python -m epn_lightning.sim.simulate --preset all
	$(BIN)/python -m epn_lightning.sim.counterfactual --preset highd-interaction --seed 7 --duration 96 --out src/epn_lightning/sample_data/highd-counterfactual
	$(BIN)/python -m epn_lightning.sim.counterfactual --preset ngsim-interaction --seed 7 --duration 96 --out src/epn_lightning/sample_data/ngsim-counterfactual

simulate-eval: install ## Simulate the larger highD-format evaluation recording (data=highd_sim_eval) into data/sim/
	$(BIN)/python -m epn_lightning.sim.simulate --preset highd-eval --out data/sim

simulate-counterfactual: install ## Counterfactual scenes of a preset's whole recording into data/sim/: make simulate-counterfactual PRESET=ngsim-interaction SEED=8 [DURATION=420]
	$(BIN)/python -m epn_lightning.sim.counterfactual --preset $(or $(PRESET),highd-interaction) --seed $(or $(SEED),7) $(if $(DURATION),--duration $(DURATION)) --out data/sim/$(or $(PRESET),highd-interaction)-counterfactual-$(or $(SEED),7)

simulate-counterfactual-train: install ## Counterfactual training scenes (SUMO seeds 9, 10; 420 s each) for experiment=causal_mix: make simulate-counterfactual-train [PRESET=ngsim-interaction]
	$(MAKE) simulate-counterfactual PRESET=$(or $(PRESET),highd-interaction) SEED=9 DURATION=420
	$(MAKE) simulate-counterfactual PRESET=$(or $(PRESET),highd-interaction) SEED=10 DURATION=420

clean: ## Remove caches and the virtual environment; keeps outputs/ (see clean-outputs)
	rm -rf .cache .pytest_cache .ruff_cache $(VENV)
	find . -name __pycache__ -type d -prune -exec rm -rf {} +

clean-outputs: ## Remove outputs/, multirun/, wandb/ (every run and checkpoint): asks, or CONFIRM=yes
	@echo "clean-outputs: this deletes outputs/, multirun/ and wandb/: every run directory, trained checkpoints included."
	@if [ "$(CONFIRM)" = yes ]; then :; \
	elif [ -t 0 ]; then printf 'Type yes to delete them: '; read answer; \
		[ "$$answer" = yes ] || { echo "clean-outputs: nothing deleted"; exit 1; }; \
	else echo "clean-outputs: nothing deleted: not a terminal; run make clean-outputs CONFIRM=yes"; exit 1; fi
	rm -rf outputs multirun wandb
