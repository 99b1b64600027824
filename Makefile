# Two entry points (README "Quick start"): `make demo` and `make test`.
# Each creates the virtual environment .venv and installs flexsim into it.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test venv clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[test]'
	$(VENV)/bin/python -m flexsim.simulate.two_link_nonlinear  # compile the numba kernels once: the nonlinear arm
	$(VENV)/bin/python -m flexsim.simulate.nonlinear_kernel  # and the friction replay
	$(VENV)/bin/python -c "from flexsim.simulate.integrators.modal import compile_kernel; compile_kernel()"  # and the modal recurrence
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/flexsim run scenarios/liu2016_open_loop.toml -o results/liu2016_open_loop.h5
	$(VENV)/bin/flexsim plot results/liu2016_open_loop.h5 -o results/liu2016_open_loop.png
	@echo "archive: results/liu2016_open_loop.h5   plot: results/liu2016_open_loop.png"

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q

clean:
	rm -rf $(VENV) build *.egg-info
