# The two set-up commands of the README:
#   make run   - create .venv, install sensorimotor (with the reproduce peers), start the
#                system and run the demo
#   make test  - create .venv, install sensorimotor with its test extras, lint and run the suite
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin

.PHONY: run test lint install install-test clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip >/dev/null

install: $(BIN)/python
	$(BIN)/pip install -e '.[peers]' >/dev/null

install-test: $(BIN)/python
	$(BIN)/pip install -e '.[test]' >/dev/null

run: install
	$(BIN)/sensorimotor up --demo reach

lint: install-test
	$(BIN)/ruff check shared services tests docs/examples

test: install-test lint
	$(BIN)/python -m pytest -q

clean:
	rm -rf $(VENV) build *.egg-info
