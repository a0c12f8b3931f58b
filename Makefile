# One entry point for every job. `make help` lists them.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# Debian packages: offscreen GL for videos, TeX for the PDFs, poppler for PDF checks.
GL_PACKAGES  := libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libosmesa6
TEX_PACKAGES := pandoc texlive-xetex texlive-fonts-recommended texlive-plain-generic fonts-dejavu-core \
                fonts-dejavu-extra poppler-utils

.PHONY: help venv test system-deps proofs report train clean-venv

help:
	@echo "make test         set up .venv from requirements.txt if needed, then run the test suite"
	@echo "make system-deps  apt-get install the GL and TeX packages (needs root or sudo)"
	@echo "make proofs       build build/proofs.pdf from proofs/problem1.md"
	@echo "make report       set up everything, execute the notebooks, write build/hw4_report.pdf + build/hw4_submission.py"
	@echo "make train        the reference runs in results/ (resumable: run it again after a stop)"
	@echo "make venv         only set up .venv"

$(STAMP): requirements.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps -e .
	touch $@

venv: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

# Installs only what is missing; as root or with sudo, else prints the command to run.
system-deps:
	@missing=$$(for p in $(GL_PACKAGES) $(TEX_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || echo $$p; done); \
	if [ -z "$$missing" ]; then echo "system packages: all present"; exit 0; fi; \
	if [ "$$(id -u)" = 0 ]; then SUDO=; elif command -v sudo >/dev/null; then SUDO=sudo; else \
	  echo "missing Debian packages; run: sudo apt-get install -y --no-install-recommends" $$missing; exit 1; fi; \
	echo "installing:" $$missing; \
	$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq \
	  --no-install-recommends $$missing >/dev/null

report: $(STAMP) system-deps
	$(PY) -m hw4lib report $(REPORT_FLAGS)

# Reference runs: shipped defaults, SEEDS in parallel on WORKERS processes, except that TD3 explores
# with the handout's target actor, as in the runs the report shows (TD3Config's default is the online
# actor; its runs are results/ablations/td3-online).
SEEDS   ?= 0 1 2 3 4
WORKERS ?= 2
STEPS   ?= 300000
train: $(STAMP)
	$(PY) -m hw4lib train --algo td3 --env Hopper-v5 --total-steps $(STEPS) --seeds $(SEEDS) \
	  --behavior-actor target --workers $(WORKERS) --resume --run-dir results/td3
	$(PY) -m hw4lib train --algo ddpg --env Hopper-v5 --total-steps $(STEPS) --seeds $(SEEDS) \
	  --workers $(WORKERS) --resume --run-dir results/ddpg

proofs: $(STAMP)
	$(PY) proofs/build.py --out build/proofs.pdf

clean-venv:
	rm -rf $(VENV)
