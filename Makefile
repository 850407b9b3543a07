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

.PHONY: install demo test docs lint bench clean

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

# The API reference (pdoc, from the docstrings) in build/api; any pdoc warning fails it.
docs: $(STAMP)
	$(BIN)/python scripts/build_docs.py build/api

bench: $(STAMP)
	$(BIN)/python -m pip install -e ".[bench]"
	for b in benchmarks/[a-z]*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) runs build .pytest_cache .hypothesis
