# Two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Optional extras `make test` installs so that their tests run rather than skip.
EXTRAS := dev,rl,ray,search

.PHONY: demo test test-numerics docs test-all bench lint format clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

# Reinstall only when the dependency files change, so a second run starts in seconds.
$(STAMP): pyproject.toml constraints.txt | $(BIN)/python
	$(BIN)/pip install --quiet -c constraints.txt -e '.[$(EXTRAS)]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/testbed compare --world warehouse --seeds 3 --out results/demo

# Parallel workers, one per core (pytest-xdist).
test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto

# The tests that compare two implementations (-m numerics), again on generic code paths:
# numpy without its AVX-512 kernels, numba compiling for a generic x86-64. Their bounds
# (tests/README.md) must hold on any CPU, not only this one. numpy only warns about a name
# it does not know, so the first line checks that the kernels are off.
NUMERICS_ENV := NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR" NUMBA_CPU_NAME=generic
test-numerics: $(STAMP)
	$(NUMERICS_ENV) $(BIN)/python -c 'from numpy._core._multiarray_umath import __cpu_features__ as f; on = [k for k in ("X86_V4", "AVX512_ICL", "AVX512_SPR") if f.get(k)]; assert not on, f"numpy still uses {on}"'
	$(NUMERICS_ENV) $(BIN)/python -m pytest -q -n auto -m numerics

# The documentation site into docs/_site/ (open docs/_site/index.html); --strict: a broken
# link, a missing page or a reference that does not resolve fails the build.
DOCS_STAMP := $(VENV)/.docs-installed
$(DOCS_STAMP): pyproject.toml constraints.txt $(STAMP)
	$(BIN)/pip install --quiet -c constraints.txt -e '.[docs]'
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 DISABLE_MKDOCS_2_WARNING=true $(BIN)/mkdocs build --strict -f docs/mkdocs.yml

bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

clean:
	rm -rf $(VENV) results .pytest_cache docs/_site
