# The two commands of the README:  make demo  (the main job)  and  make test  (the tests).
# Both create the virtual environment and build the FMUs when they are missing or stale.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test fmus bench clean chromium mutation

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

fmus: $(STAMP)
	$(PY) build/build_fmus.py

demo: fmus
	$(PY) -m takeover study

# the browser test (tests/live/test_browser.py) drives Debian's chromium through playwright
chromium:
	@test -x /usr/bin/chromium || (apt-get update -qq && apt-get install -y -qq chromium)

test: fmus chromium
	$(PY) -m pytest -q $(PYTEST_ARGS)

# mutation run over the model cores (cosmic-ray, on a copy of the tree in .mutation/; not in CI;
# about 35 minutes on one loaded core): the score and the surviving mutants, see docs/testing.md
mutation: fmus
	$(PY) -m pip install --quiet -e '.[test,mutation]'
	nice $(PY) build/mutation.py $(MUTATION_ARGS)

bench: fmus
	$(PY) -m benchmarks

clean:
	rm -rf build/out results .pytest_cache
