# Two commands do all the set-up on a fresh machine:
#   make demo   - install (first time only) and run the main job
#   make test   - install (first time only) and run the test suite
# The virtual environment sees system site-packages, so a torch you installed yourself
# (for example a CUDA build) is used as is; otherwise the pinned CPU wheel is installed.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
TORCH_CPU ?= torch==2.13.0
# Elsewhere, add e.g. TORCH_ARGS="--index-url https://download.pytorch.org/whl/cpu" for the CPU build.
TORCH_ARGS ?=
STAMP := $(VENV)/.installed

.PHONY: install demo test lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv --system-site-packages $(VENV)
	$(BIN)/python -c "import torch" 2>/dev/null || \
		$(BIN)/python -m pip install "$(TORCH_CPU)" $(TORCH_ARGS)
	$(BIN)/python -m pip install -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/cueball demo --out runs/demo

test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks scripts
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python -m pip install -e ".[bench]"
	$(BIN)/python benchmarks/physics.py
	$(BIN)/python benchmarks/render.py
	$(BIN)/python benchmarks/generate.py
	$(BIN)/python benchmarks/loader.py
	$(BIN)/python benchmarks/train.py
	$(BIN)/python benchmarks/evaluate.py
	$(BIN)/python benchmarks/predict_step.py
	$(BIN)/python benchmarks/plan.py
	$(BIN)/python benchmarks/plan_budget.py
	$(BIN)/python benchmarks/env.py
	$(BIN)/python benchmarks/serve.py
	$(BIN)/python benchmarks/cli_startup.py

clean:
	rm -rf $(VENV) runs .pytest_cache .hypothesis
