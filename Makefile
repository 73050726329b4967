# aoaswarm: `make demo` and `make test` do all set-up on a fresh machine with python3.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PIP_FLAGS := -c constraints.txt

.PHONY: demo test venv lint chromium clean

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

# Debian's Chromium for the report's browser check (tests/experiments, Playwright drives it):
# installed with apt-get when missing and running as root; otherwise that one test skips.
APT := DEBIAN_FRONTEND=noninteractive apt-get -qq -o DPkg::Lock::Timeout=600
chromium:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || \
	{ [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	  $(APT) update >/dev/null 2>&1 && $(APT) install -y chromium >/dev/null 2>&1; } || \
	echo "make chromium: Chromium is not installed (needs root and apt-get); the browser test skips" >&2

test: $(VENV)/.test-installed lint chromium
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) out .pytest_cache
