# The two commands: `make demo` (main job on the built-in lab) and `make test` (the suite).
# Both create .venv, install torch first and explicitly (an open range pulls a multi-GB CUDA build),
# then the project with its extras, and the system libraries headless MuJoCo needs (apt-get, when root).
SHELL := /bin/bash
PY ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: setup demo test bench clean

$(STAMP): pyproject.toml scripts/install_system_deps.sh
	bash scripts/install_system_deps.sh
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q "$(TORCH_SPEC)"
	$(BIN)/python -m pip install -q -e ".[sim,dev]"
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/nerfaug demo --out runs/demo $(DEMO_ARGS)

test: $(STAMP)
	$(BIN)/python -m pytest tests -p no:cacheprovider --durations=25; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

clean:
	rm -rf $(VENV) runs
