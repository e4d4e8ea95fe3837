# The two commands of the README: `make demo` (the main job) and `make test` (everything, as CI runs it);
# `make test` runs on two processes, each test file in one (so a module's fixtures are built once),
# after `make libero` has built LIBERO's environment (its test runs episodes of every suite);
# `make test-fast` leaves out the tests marked slow (those that run CLIs or trainings), on two processes.
VENV ?= .venv
LIBERO_VENV ?= .venv-libero
export OMP_NUM_THREADS ?= 1
export MUJOCO_GL ?= egl

.PHONY: demo test test-fast setup libero

$(VENV)/.installed: pyproject.toml scripts/setup.sh
	bash scripts/setup.sh $(VENV)
	touch $@

setup: $(VENV)/.installed

# LIBERO's environment beside .venv (hf-libero pins an older MuJoCo; docs/simulators.md, "LIBERO")
$(LIBERO_VENV)/.installed: $(VENV)/.installed scripts/setup_libero.sh
	bash scripts/setup_libero.sh $(VENV) $(LIBERO_VENV)
	touch $@

libero: $(LIBERO_VENV)/.installed

demo: $(VENV)/.installed
	$(VENV)/bin/patchwam-demo --output outputs/demo

test: $(VENV)/.installed $(LIBERO_VENV)/.installed
	$(VENV)/bin/python -m pytest -n 2 --dist loadfile

test-fast: $(VENV)/.installed
	$(VENV)/bin/python -m pytest -m "not slow" -n 2
