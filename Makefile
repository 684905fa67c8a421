# Everything a fresh machine needs: `make demo` runs the default mission, `make test` the tests.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
OUT    ?= out

.PHONY: demo test test-fast bench clean browser

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $@

demo: $(BIN)/.installed
	$(BIN)/flatnav run --scenario paper --out $(OUT)/paper --force

# headless Chromium, from Debian's packages, for the report's browser test
browser:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || \
	  { echo "installing chromium (Debian's package) for the report's browser test"; \
	    apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium; }

# two passes (tests/conftest.py): two at a time, a module's tests on one worker, then the
# serial ones (real-time flights, wall-clock watchdogs) alone; each lists its 15 slowest,
# and the second runs even when the first failed
test: $(BIN)/.installed browser
	$(BIN)/python tests/prerequisites.py
	status=0; \
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m "not serial" --durations=15 || status=$$?; \
	$(BIN)/python -m pytest -q -m serial --durations=15 || status=$$?; \
	exit $$status

# the pure core, codecs and protocols: no process, no Zenoh, no flight (tests/conftest.py)
test-fast: $(BIN)/.installed
	HYPOTHESIS_PROFILE=fast $(BIN)/python -m pytest -q -m fast

bench: $(BIN)/.installed
	$(BIN)/flatnav bench --out docs/benchmarks.json

clean:
	rm -rf $(VENV) $(OUT)
