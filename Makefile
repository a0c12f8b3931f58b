# One entry point for every job. `make help` lists them.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# Debian packages: offscreen GL for videos, TeX for the PDFs, poppler for PDF checks.
GL_PACKAGES  := libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libosmesa6
TEX_PACKAGES := pandoc texlive-xetex texlive-fonts-recommended texlive-plain-generic fonts-dejavu-core poppler-utils

.PHONY: help venv test system-deps proofs clean-venv

help:
	@echo "make test         set up .venv from requirements.txt if needed, then run the test suite"
	@echo "make system-deps  apt-get install the GL and TeX packages (needs root or sudo)"
	@echo "make proofs       build build/proofs.pdf from proofs/problem1.md"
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

system-deps:
	@if [ "$$(id -u)" = 0 ]; then SUDO=; elif command -v sudo >/dev/null; then SUDO=sudo; else \
	  echo "run as root: apt-get install -y --no-install-recommends $(GL_PACKAGES) $(TEX_PACKAGES)"; exit 1; fi; \
	$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq --no-install-recommends \
	  $(GL_PACKAGES) $(TEX_PACKAGES) >/dev/null

proofs: $(STAMP)
	$(PY) proofs/build.py --out build/proofs.pdf

clean-venv:
	rm -rf $(VENV)
