# The two commands: `make demo` (set up, build the demo corpus, train, make stimuli, serve the study) and
# `make test` (set up, run the whole suite). Both set everything up from nothing and are idempotent.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
DEMO := demo
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
HOST ?= 127.0.0.1
PORT ?= 5000

.PHONY: setup python-env node-env system-packages test demo serve lint bench clean

setup: system-packages python-env node-env

python-env: $(VENV)/.installed
$(VENV)/.installed: pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	@# torch first and exactly: this version is the CPU build on the project machines
	$(PIP) install --quiet torch==2.13.0
	$(PIP) install --quiet -e '.[dev,bench]'
	@touch $@

node-env: node_modules/.installed
node_modules/.installed: package.json package-lock.json
	npm ci --no-audit --no-fund --loglevel=error
	@touch $@

# Debian's chromium drives the browser tests (Playwright downloads no browser of its own here).
# Debian packages whose command has the package's name: chromium (browser tests, render), ffmpeg (render),
# espeak-ng (the study's spoken checks: python -m generator spoken-checks, tests/generator/test_spoken_checks.py)
SYSTEM_PACKAGES := chromium ffmpeg espeak-ng
system-packages:
	@missing=""; for p in $(SYSTEM_PACKAGES); do command -v $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then $(SUDO) apt-get update -q && \
		$(SUDO) DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $$missing; fi

test: setup
	$(PY) -m pytest

lint: python-env
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# ---- the demo: each step is a file target, so a second `make demo` redoes only what changed ----
# STUDY_DEFINITION (a study definition JSON; default study/definitions/paper.json) picks the stimulus set the
# demo serves: the paper's three conditions (demo/stimuli) for paper.json, else the set with the extra
# systems (demo/stimuli-systems: original, predicted, mismatched, rnn, untrained; docs/manifest.md), which
# costs a short extra training of the simple-RNN baseline. DEMO_SET=paper|systems overrides the choice. Each
# definition gets its own database (demo/study.db for the paper's, demo/study-NAME.db for NAME.json).
DEFINITION_NAME := $(basename $(notdir $(or $(STUDY_DEFINITION),paper.json)))
DEMO_SET ?= $(if $(filter paper,$(DEFINITION_NAME)),paper,systems)
DEMO_STIMULI := $(DEMO)/$(if $(filter systems,$(DEMO_SET)),stimuli-systems,stimuli)
DEMO_DB := $(DEMO)/$(if $(filter paper,$(DEFINITION_NAME)),study,study-$(DEFINITION_NAME)).db
RNN_EPOCHS := 10

$(DEMO)/corpus/split.json: | python-env
	$(PY) -m generator demo-corpus -o $(DEMO)/corpus
	$(PY) -m generator dataset-info $(DEMO)/corpus

$(DEMO)/runs/bilstm/best.pt: $(DEMO)/corpus/split.json
	$(PY) -m generator train $(DEMO)/corpus --preset demo -o $(DEMO)/runs/bilstm

# the simple-RNN baseline, trained briefly (about 20 s): a weaker system for the protocols with many conditions
$(DEMO)/runs/rnn/best.pt: $(DEMO)/corpus/split.json
	$(PY) -m generator train $(DEMO)/corpus --preset demo-rnn --epochs $(RNN_EPOCHS) -o $(DEMO)/runs/rnn

$(DEMO)/stimuli/manifest.json: $(DEMO)/runs/bilstm/best.pt
	$(PY) -m generator stimuli $(DEMO)/corpus --checkpoint $(DEMO)/runs/bilstm/best.pt \
		-o $(DEMO)/stimuli --force
	$(PY) -m generator check-stimuli $(DEMO)/stimuli

$(DEMO)/stimuli-systems/manifest.json: $(DEMO)/runs/bilstm/best.pt $(DEMO)/runs/rnn/best.pt
	$(PY) -m generator stimuli $(DEMO)/corpus --checkpoint $(DEMO)/runs/bilstm/best.pt \
		--extra rnn=$(DEMO)/runs/rnn/best.pt --untrained untrained \
		--study-id corpus-systems -o $(DEMO)/stimuli-systems --force
	$(PY) -m generator check-stimuli $(DEMO)/stimuli-systems

# The spoken checks beside a set (espeak-ng): the sound check's digits, the in-trial instructions (answer-2,
# answer-6) and the slider pages' "please rate this one N" clips (rate-23, rate-48, rate-81). Their own
# target: a new set (stimuli --force) deletes them, and a set made before this step gets them too.
$(DEMO)/%/checks.json: $(DEMO)/%/manifest.json
	$(PY) -m generator spoken-checks -o $(DEMO)/$*

# The analysis on a simulated export (20 participants, the paper's design) until people have taken the study
$(DEMO)/report/report.md: | python-env
	$(PY) -m analysis simulate $(DEMO)/simulated-ratings.csv --participants 20 --seed 0
	$(PY) analysis/report.py $(DEMO)/simulated-ratings.csv -o $(DEMO)/report

demo: setup $(DEMO_STIMULI)/checks.json $(DEMO)/report/report.md
	@echo
	@echo "demo corpus (synthetic):  $(DEMO)/corpus   (python -m generator dataset-info $(DEMO)/corpus)"
	@echo "checkpoint, loss curve:   $(DEMO)/runs/bilstm/best.pt, $(DEMO)/runs/bilstm/loss.png"
	@echo "stimuli and manifest:     $(DEMO_STIMULI)/manifest.json"
	@echo "study definition:         $(or $(STUDY_DEFINITION),study/definitions/paper.json) (database $(DEMO_DB))"
	@echo "analysis of a SIMULATED export: $(DEMO)/report/report.html"
	@mkdir -p $(DEMO)
	@test -s $(DEMO)/researcher-password || \
		(umask 077; $(PY) -c 'import secrets; print(secrets.token_urlsafe(12))' > $(DEMO)/researcher-password)
	@echo "researcher password (user researcher), kept in $(DEMO)/researcher-password: $$(cat $(DEMO)/researcher-password)"
	@# one process: the researcher login's throttle counts in memory (several workers need Redis, docs/deploy.md)
	@STUDY_WORKERS=1 STUDY_DATABASE_URL=sqlite:///$(CURDIR)/$(DEMO_DB) STUDY_STIMULI_DIR=$(DEMO_STIMULI) \
		$(if $(STUDY_DEFINITION),STUDY_DEFINITION=$(abspath $(STUDY_DEFINITION))) \
		STUDY_RESEARCHER_PASSWORD=$$(cat $(DEMO)/researcher-password) HOST=$(HOST) PORT=$(PORT) bash scripts/serve.sh

serve: setup
	HOST=$(HOST) PORT=$(PORT) bash scripts/serve.sh

bench: setup
	$(PY) -m bench.bvh
	$(PY) -m bench.inference
	$(PY) -m bench.train
	$(PY) -m bench.analysis
	$(PY) -m bench.load
	$(PY) -m bench.restart
	$(PY) -m bench.pageload
	$(PY) -m bench.render

clean:
	rm -rf $(DEMO) .pytest_cache test-artifacts
