# Two commands set up a fresh machine and do the job: `make demo` and `make test`.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
TORCH   := torch==2.13.0

.PHONY: setup demo test lint bench clean

setup: $(STAMP)

# torch is installed first and pinned so that pip never pulls a multi-GB CUDA build. The install compiles the
# C extensions (setup.py: the fused cost-volume kernels, the heads' conv, fusion's consistency check), so a change
# to them re-runs this step.
$(STAMP): pyproject.toml setup.py ramvsnet/models/_fused_cost.c ramvsnet/models/_head_conv.c \
		ramvsnet/models/_vectors.h ramvsnet/pointcloud/_consistency.c
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/python -m pip install -q $(TORCH)
	$(BIN)/python -m pip install -q -e ".[workbench,dev]"
	touch $(STAMP)

demo: setup
	$(BIN)/ramvsnet demo --out demo_run

lint: setup
	$(BIN)/ruff check ramvsnet workbench tests bench notebooks

test: setup lint
	$(BIN)/python -m pytest -n 2 tests

bench: setup
	$(BIN)/python -m bench.run

clean:
	rm -rf $(VENV) demo_run .pytest_cache
