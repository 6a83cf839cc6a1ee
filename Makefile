# pneumpc — the two README commands live here.
#   make reproduce   set up, then run the full reproduction report into results/
#   make test        set up, then run the whole test suite
# Each target creates its own virtual environment (.venv) on first use and
# re-installs only when pyproject.toml changes.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= results

.PHONY: test reproduce quick bench clean-venv

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[all,test]'
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q

reproduce: $(STAMP)
	$(BIN)/pneumpc reproduce --out $(OUT)

quick: $(STAMP)
	$(BIN)/pneumpc reproduce --quick --out $(OUT)-quick

bench: $(STAMP)
	$(BIN)/pneumpc bench --json

clean-venv:
	rm -rf $(VENV)
