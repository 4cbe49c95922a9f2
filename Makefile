# Two commands set everything up on a fresh machine: `make demo` and `make test`.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
MPIRUN := $(VENV)/bin/mpirun

.PHONY: demo test test-serial test-parallel venv clean-meshes

venv: $(STAMP)

# Rebuilt only when the venv is missing or pyproject.toml changed, so set-up is quick when done.
$(STAMP): pyproject.toml
	@test -x $(PY) || { PYBIN="$$(bash tools/find-python.sh)" || exit 1; \
	  echo "creating $(VENV) with $$PYBIN"; "$$PYBIN" -m venv $(VENV); }
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@touch $(STAMP)

# The package's bytecode, compiled when a source changes: Python would write it on first import,
# but not where PYTHONDONTWRITEBYTECODE is set, and then every run compiles ~80 modules (~0.1 s).
BYTECODE := $(VENV)/.bytecode
$(BYTECODE): $(STAMP) $(shell find src -name '*.py')
	@$(PY) -m compileall -q src/cornea_fenicsx
	@touch $(BYTECODE)

demo: $(STAMP) $(BYTECODE)
	$(VENV)/bin/cornea run demos/healthy-inflation.toml -o results/healthy-inflation
	@echo "results in results/healthy-inflation (summary.json, curve.csv, iop_apex.png, si_profile.png, fields/)"

test: test-serial test-parallel

# pytest exits 5 when no test ran: that is a failure here, as any other non-zero status.
# One MPI rank per test, spread over two pytest-xdist workers (the machines have 2 cores);
# loadscope keeps a module's tests, and so its module-scoped model fixtures, on one worker.
test-serial: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider -n 2 --dist loadscope tests

test-parallel: $(STAMP)
	$(MPIRUN) -n 2 $(PY) -m pytest -q -p no:cacheprovider tests -m "not serial" -x

clean-meshes:
	rm -f meshes/*.msh meshes/*.json
