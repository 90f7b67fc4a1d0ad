# Two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[apps,fast,test]'
	touch $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(PY) -m quadrotor all --mpc --out results
	MPLBACKEND=Agg $(PY) -m robotarium_app --out results
	MPLBACKEND=Agg $(PY) -m robotarium_app --robots 20 --out results

test: $(STAMP)
	$(PY) -m ruff check .
	MPLBACKEND=Agg $(PY) -m pytest -q -n auto --dist loadfile

bench: $(STAMP)
	$(PY) -m pip install --quiet -e '.[apps,fast,test,bench]'
	MPLBACKEND=Agg $(PY) -m benchmarks --out results/benchmarks.json

clean:
	rm -rf $(VENV) results .pytest_cache .hypothesis
