# Two commands on a fresh machine with Python 3.11 and make: `make demo`, `make test`.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
EXAMPLES := $(wildcard examples/*.mar)
# Blender as a Python module, in a venv of its own (never with usd-core: both bring a libusd),
# driven by the tests through subprocess (tests/test_blender.py, docs/usd.md "Blender").
BLENDER_VENV := .venv-blender
BPY := bpy==5.0.1

.PHONY: demo test bench lint architecture editors grammar fuzz clean

$(BIN)/python:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or make PYTHON=python3)"; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/python
	$(BIN)/pip install --quiet -e '.[test]'
	touch $@ $(VENV)/.installed

demo: $(VENV)/.installed
	@mkdir -p out
	@for f in $(EXAMPLES); do \
	  stem=$$(basename $$f .mar); \
	  $(BIN)/marionette compile $$f -o out/$$stem.usda || exit $$?; \
	done
	@for style in stick cloud; do \
	  $(BIN)/marionette render examples/wave.mar -o out/wave.$$style.png --frames 22 --style $$style || exit $$?; \
	done
	@$(BIN)/marionette render examples/walk.mar -o out/walk.sheet.png --sheet 12 --size 320x240

$(BLENDER_VENV)/.installed: Makefile
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH (or make PYTHON=python3)"; exit 2; }
	$(PYTHON) -m venv $(BLENDER_VENV)
	$(BLENDER_VENV)/bin/python -m pip install --quiet '$(BPY)'
	touch $@

test: $(VENV)/.installed-test $(BLENDER_VENV)/.installed
	$(BIN)/ruff check marionette_lang tests bench
	$(BIN)/python -m pytest -q

bench: $(VENV)/.installed-test
	$(BIN)/python -m bench

# The fuzz harness of `make test`, longer and on new seeds; failing inputs are kept in tests/fixtures/fuzz
# (docs/fuzzing.md). `make fuzz FUZZ_BUDGET=3600 FUZZ_SEED=7` runs an hour from seed 7.
FUZZ_BUDGET ?= 600
fuzz: $(VENV)/.installed-test
	FUZZ_BUDGET=$(FUZZ_BUDGET) $(BIN)/python tests/fuzz_harness.py long

lint: $(VENV)/.installed-test
	$(BIN)/ruff check marionette_lang tests bench

architecture: $(BIN)/python  # rewrite docs/architecture.md's picture of the packages from their imports
	$(BIN)/python tests/architecture.py

editors: $(VENV)/.installed  # rewrite the TextMate grammars in editors/textmate from the lexer's rules
	$(BIN)/python -m marionette_lang.highlight.textmate

grammar: $(VENV)/.installed  # rewrite the stored parser tables (grammar/tables.json) after changing marionette.lark
	$(BIN)/python -c "from marionette_lang.grammar.tables import main; main()"

clean:
	rm -rf $(VENV) $(BLENDER_VENV) out .pytest_cache
