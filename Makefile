# fwflock: `make demo` installs and runs the main job; `make test` installs and runs the checks.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# The CPU build of torch lies on these machines' disk; a plain `torch` requirement with no torch
# installed would pull a multi-GB CUDA build. Install the pin first, then the package (torch>=2.4).
TORCH_PIN ?= torch==2.13.0
STAMP := $(VENV)/.installed

.PHONY: install demo test test-slow docs figures lint format bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)

$(STAMP): pyproject.toml Makefile | $(BIN)/python
	$(BIN)/python -m pip install --quiet "$(TORCH_PIN)"
	$(BIN)/python -m pip install --quiet -e ".[dev,ray,onnx,highfi,gcs,mavlink]"
	# MAVProxy, the console ground station a test connects to a simulated vehicle: its wheel also
	# requires vtk and opencv (for its 3-D map module, which the console does not load), so it is
	# installed without them and with the dependencies its console uses.
	$(BIN)/python -m pip install --quiet --no-deps "mavproxy==1.8.75"
	$(BIN)/python -m pip install --quiet defusedxml pynmeagps pyserial
	touch $(STAMP)

install: $(STAMP)

# The main job, with the shipped SEMP policy: the dynamic-squad test (Fig. 5), a reduced Table II
# (n = 4, 6, 8, 10; 50 test flocks each) and the leader suite, beside the rule-based reference controller.
demo: install
	$(BIN)/fwflock squad --checkpoint semp --out runs/demo/squad
	$(BIN)/fwflock compare --checkpoint rule semp --leader random --followers 4 6 8 10 --episodes 50 \
		--json runs/demo/table2.json
	$(BIN)/fwflock compare --checkpoint rule semp --leader suite --followers 6 --episodes 20 \
		--json runs/demo/suite.json

lint: install
	$(BIN)/ruff check src tests benchmarks experiments
	$(BIN)/ruff format --check src tests benchmarks experiments
	$(BIN)/mypy

format: install
	$(BIN)/ruff format src tests benchmarks experiments
	$(BIN)/ruff check --fix src tests benchmarks experiments

test: lint
	$(BIN)/python -m pytest -q -rs

# The checks kept out of the default run (a few minutes; CI runs them after `make test`).
test-slow: install
	$(BIN)/python -m pytest -q -rs -m slow

# The README's picture: the dynamic-squad test (Fig. 5) flown by the shipped SEMP policy.
figures: install
	$(BIN)/fwflock squad --checkpoint semp --out runs/figures/squad --no-gif
	mkdir -p docs/img && cp runs/figures/squad/squad.png docs/img/squad.png
	$(BIN)/python benchmarks/gcs.py --controllers semp --backends kinematic --repeats 1 --live 10 --screenshot docs/img/gcs.png

# The manual (docs/, MkDocs): a strict build, so a broken link or a missing page fails.
docs: install
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

bench: install
	$(BIN)/python benchmarks/sim_throughput.py

clean:
	rm -rf $(VENV) runs site .pytest_cache .ruff_cache
