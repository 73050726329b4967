# aoaswarm: `make demo` and `make test` do all set-up on a fresh machine with python3.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PIP_FLAGS := -c constraints.txt

.PHONY: demo test venv lint clean

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip setuptools wheel -q

$(VENV)/.demo-installed: $(BIN)/activate pyproject.toml constraints.txt
	$(BIN)/pip install -q $(PIP_FLAGS) -e .
	touch $@

$(VENV)/.test-installed: $(BIN)/activate pyproject.toml constraints.txt
	$(BIN)/pip install -q $(PIP_FLAGS) -e ".[test,train,dask]"
	touch $@ $(VENV)/.demo-installed

demo: $(VENV)/.demo-installed
	$(BIN)/aoaswarm reproduce --quick --out out

lint: $(VENV)/.test-installed
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test: $(VENV)/.test-installed lint
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) out .pytest_cache
