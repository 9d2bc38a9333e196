# Two commands for a newcomer: `make train` and `make test`.
# Both create .venv/ when missing, install the package with its extras and the
# system GL libraries MuJoCo needs for headless rendering, then do their job.

PYTHON ?= python3
VENV ?= .venv
TORCH ?= torch==2.13.0
ENV_ID ?= RoboKoop/cartpole-swingup-v0
TRAIN_ARGS ?= --eval-freq 1250 --eval-episodes 5 -tb runs
# SEED=N fixes the run's seed (by default the zoo draws one)
SEED ?=
CHECKPOINT_DIR ?= checkpoints/$(ENV_ID)
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup train test test-slow lint docs system-libs test-services

setup: system-libs $(STAMP)

$(STAMP): setup.cfg pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet "$(TORCH)"
	$(PY) -m pip install --quiet -e ".[zoo,tests]"
	touch $(STAMP)

# EGL through Mesa renders MuJoCo on the CPU (llvmpipe); install it only when missing.
system-libs:
	@if ! ldconfig -p | grep -q 'libEGL.so.1' || ! ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1; then \
		echo "Installing the EGL/Mesa libraries MuJoCo needs for headless rendering"; \
		SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
		$$SUDO apt-get update -qq && $$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
			libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 ; \
	fi

# Train RoboKoop on the default task through the RL Zoo (CPU profile), with a progress bar; the model is saved under logs/.
# Checkpoints go atomically to $(CHECKPOINT_DIR) every 2500 steps: after a crash, `make train` again resumes the run exactly.
# TensorBoard logs go to runs/ (`tensorboard --logdir runs`; docs/diagnostics.md says what each curve shows).
train: setup
	$(PY) zoo_scripts/train.py --algo robokoop --env $(ENV_ID) -conf hyperparams/robokoop_cpu.yml --progress \
		--checkpoint-dir $(CHECKPOINT_DIR) --checkpoint-freq 2500 $(if $(SEED),--seed $(SEED)) $(TRAIN_ARGS)

lint: setup
	$(VENV)/bin/ruff check sb3_robokoop tests zoo_scripts custom_envs.py

# The documentation: the guides under docs/ and the API reference from the docstrings, warnings as errors.
docs: setup
	$(VENV)/bin/python -m sphinx -W --keep-going -b html docs docs/_build/html
	@echo "open docs/_build/html/index.html"

# The PostgreSQL server of the shared-study test (tests/postgres.py starts a throwaway one). Without it the test skips,
# except under CI (CI=true), where a failed install fails the run and the test fails instead of skipping.
test-services:
	@if ! ls /usr/lib/postgresql/*/bin/pg_ctl >/dev/null 2>&1; then \
		echo "Installing the PostgreSQL server for the shared Optuna study test"; \
		SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
		( $$SUDO apt-get update -qq && $$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
			postgresql ) || { [ "$$CI" != true ] || exit 1; echo "PostgreSQL could not be installed: its test will skip"; }; \
	fi

test: lint test-services
	$(VENV)/bin/python -m pytest -q

# The slow checks only (pixel learning checks, stress): tens of minutes on a 2-core CPU.
test-slow: setup
	$(VENV)/bin/python -m pytest -q -m slow
