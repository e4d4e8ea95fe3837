# The two commands of the README: `make demo` (the main job) and `make test`.
VENV ?= .venv
export OMP_NUM_THREADS ?= 1
export MUJOCO_GL ?= egl

.PHONY: demo test setup

$(VENV)/.installed: pyproject.toml scripts/setup.sh
	bash scripts/setup.sh $(VENV)
	touch $@

setup: $(VENV)/.installed

demo: $(VENV)/.installed
	$(VENV)/bin/patchwam-demo --output outputs/demo

test: $(VENV)/.installed
	$(VENV)/bin/python -m pytest
