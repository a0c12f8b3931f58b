# One entry point for every job. `make help` lists them.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# Debian packages: offscreen GL for videos, TeX for the PDFs, poppler for PDF checks, MathJax for the web
# page's math, headless Chromium for its browser test, and iproute2 (ip, ss) for the cluster-fault tests' hosts.
GL_PACKAGES  := libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libosmesa6
TEX_PACKAGES := pandoc texlive-xetex texlive-fonts-recommended texlive-plain-generic fonts-dejavu-core \
                fonts-dejavu-extra poppler-utils
WEB_PACKAGES := libjs-mathjax chromium chromium-driver
NET_PACKAGES := iproute2

.PHONY: help venv test check system-deps proofs report train bench bench-peers clean-venv

help:
	@echo "make test         set up .venv from requirements.txt if needed, then run the test suite"
	@echo "make check        the quick loop: the tests that execute no notebook, make no hosts or disk of their"
	@echo "                  own (root) and drive no browser (pytest -m, the marks of tests/conftest.py)"
	@echo "make system-deps  apt-get install the GL, TeX, MathJax, Chromium and iproute2 packages (needs root or sudo)"
	@echo "make proofs       build build/proofs.pdf from proofs/problem1.md"
	@echo "make report       set up everything, execute the notebooks, write build/hw4_report.pdf + build/hw4_submission.py"
	@echo "                  + build/hw4_report.html (the same document, videos playing, opens offline)"
	@echo "                  RUNS=DIR: from your own runs in DIR instead of the reference runs in results/"
	@echo "make train        your own runs of TD3 and DDPG as the PDF reports them (sweeps/reported.toml) into"
	@echo "                  RUNS (default runs/); STEPS (300000), SEEDS (\"0 1 2 3 4\"), WORKERS (2); resumable;"
	@echo "                  LEARNING_STARTS (10000) and EVAL_EVERY (5000) for a small budget"
	@echo "make bench        the benchmarks docs/ quote that need only requirements.txt, with the docs' arguments:"
	@echo "                  bench_routes, bench_update_breakdown, bench_start, bench_sweep, bench_render, bench_subnormal"
	@echo "                  (when CHECKPOINT, default results/td3/seed2, holds a checkpoint.pt) and"
	@echo "                  render_before_after.sh RENDER_BEFORE (8a80e4a); results in benchmarks/results/"
	@echo "                  (tens of minutes; the render ones need the GL packages of make system-deps)"
	@echo "make bench-peers  pip install -r requirements-bench.txt into .venv (SB3, SBX, JAX), then the quoted"
	@echo "                  benchmarks that need them: bench_gemm, bench_peers (256-256, 400-300), profile_step,"
	@echo "                  bench_train, and the whole-run pairs of peer_speed (hours: a 100k and a 300k pair)"
	@echo "make venv         only set up .venv"

$(STAMP): requirements.txt pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps -e .
	touch $@

venv: $(STAMP)

# One pytest worker per core (pytest-xdist), each test file's tests in one worker, one after another: they share
# its module's fixtures, and test_faults.py's root tests the machine's namespaces.
test: $(STAMP)
	$(PY) -m pytest -q -n auto --dist loadfile

check: $(STAMP)
	$(PY) -m pytest -q -n auto --dist loadfile -m "not notebook and not root and not browser and not slow"

# Installs only what is missing; as root or with sudo, else prints the command to run.
system-deps:
	@missing=$$(for p in $(GL_PACKAGES) $(TEX_PACKAGES) $(WEB_PACKAGES) $(NET_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || echo $$p; done); \
	if [ -z "$$missing" ]; then echo "system packages: all present"; exit 0; fi; \
	if [ "$$(id -u)" = 0 ]; then SUDO=; elif command -v sudo >/dev/null; then SUDO=sudo; else \
	  echo "missing Debian packages; run: sudo apt-get install -y --no-install-recommends" $$missing; exit 1; fi; \
	echo "installing:" $$missing; \
	$$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq \
	  --no-install-recommends $$missing >/dev/null

# RUNS=DIR: the PDF's Hopper sections from your own runs in DIR (see `make train`); unset: results/.
report: $(STAMP) system-deps
	$(PY) -m hw4lib report $(if $(RUNS),--runs $(RUNS)) $(REPORT_FLAGS)

# Your own runs of the reported groups (TD3 and DDPG as the PDF's 2.2 and 2.3 show them), with the settings
# declared once in sweeps/reported.toml, into RUNS (never results/, which holds the committed reference runs).
# Resumable: the same command again continues a stopped run; a larger STEPS extends finished ones.
RUNS_DIR = $(or $(RUNS),runs)
SEEDS   ?= 0 1 2 3 4
WORKERS ?= 2
STEPS   ?= 300000
train: $(STAMP)
	$(PY) -m hw4lib sweep sweeps/reported.toml --root $(RUNS_DIR) --total-steps $(STEPS) --seeds $(SEEDS) \
	  --workers $(WORKERS) $(if $(LEARNING_STARTS),--learning-starts $(LEARNING_STARTS)) \
	  $(if $(EVAL_EVERY),--eval-every $(EVAL_EVERY))

# The benchmarks docs/speed.md, docs/videos.md and docs/cluster.md quote, each with the arguments quoted there; each
# writes its JSON under benchmarks/results/ (the committed ones are the runs the docs quote: a rerun replaces them).
BENCH_STAMP   := $(VENV)/.bench-installed
CHECKPOINT    ?= results/td3/seed2
RENDER_BEFORE ?= 8a80e4a
bench: $(STAMP)
	taskset -c 0 $(PY) benchmarks/bench_routes.py --hidden 256 256 --profile
	taskset -c 0 $(PY) benchmarks/bench_routes.py --hidden 400 300
	$(PY) benchmarks/bench_update_breakdown.py
	taskset -c 0 $(PY) benchmarks/bench_start.py
	$(PY) benchmarks/bench_sweep.py
	$(PY) benchmarks/bench_render.py
	bash benchmarks/render_before_after.sh $(RENDER_BEFORE)
	@if [ -f $(CHECKPOINT)/checkpoint.pt ]; then \
	  echo "$(PY) benchmarks/bench_subnormal.py --checkpoint $(CHECKPOINT)"; \
	  $(PY) benchmarks/bench_subnormal.py --checkpoint $(CHECKPOINT); \
	else echo "bench_subnormal.py skipped: no $(CHECKPOINT)/checkpoint.pt (checkpoints are not committed; train" \
	  "one with --flush-denormals false, then make bench CHECKPOINT=its folder)"; fi

$(BENCH_STAMP): $(STAMP) requirements-bench.txt
	$(PY) -m pip install -q -r requirements-bench.txt
	touch $@

bench-peers: $(BENCH_STAMP)
	taskset -c 0 $(PY) benchmarks/bench_gemm.py
	$(PY) benchmarks/bench_peers.py --hidden 256 256 --only ours ours-blas sb3 sbx
	$(PY) benchmarks/bench_peers.py --hidden 400 300 --short 1500 --long 4500 --only ours ours-blas sb3 sbx
	$(PY) benchmarks/profile_step.py --core 0 --steps 300
	$(PY) benchmarks/bench_train.py
	$(PY) benchmarks/peer_speed.py --seed 4 --total-steps 100000
	$(PY) benchmarks/peer_speed.py --seed 8 --out benchmarks/results/peer_speed_300k.json

proofs: $(STAMP)
	$(PY) proofs/build.py --out build/proofs.pdf

clean-venv:
	rm -rf $(VENV)
