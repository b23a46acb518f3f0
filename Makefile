# Two commands do everything on a fresh machine: `make figures` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
PROFILE ?= quick
# Notebooks executed at once by `make figures`, all on one Dask cluster of two single-threaded
# workers (docs/performance.md: the workers never wait for a notebook's own cells then).
NOTEBOOK_JOBS ?= 2
# NumPy's OpenBLAS threads only slow the study's small per-block matrices down (see rfstudy/core/runtime.py).
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: figures test env bench clean

# (Re)create the environment when it is missing or older than the lock.
$(STAMP): environment.lock pyproject.toml setup.py
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q -r environment.lock
	$(VENV)/bin/python -m ipykernel install --sys-prefix --name rfstudy --display-name "Python (rfstudy)" >/dev/null
	touch $(STAMP)

env: $(STAMP)

figures: $(STAMP)
	$(PY) -m rfstudy regenerate --profile $(PROFILE) --notebook-jobs $(NOTEBOOK_JOBS)

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m rfstudy.bench all

clean:
	rm -rf results/ci .pytest_cache
