# The whole set-up on a fresh machine with Python 3.11+ and pip:
#   make demo   - installs, then runs the 2D quick sloshing case end to end
#   make test   - installs, then runs the test suite
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test bench clean

install: $(STAMP)

# Re-install only when the package definition changes; warm the numba cache once.
$(STAMP): pyproject.toml deploy/system-packages.txt
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[test]"
	@deploy/install-system-packages.sh
	$(BIN)/slosh warm-cache
	@touch $(STAMP)

demo: install
	$(BIN)/slosh run sloshing-2d --out demo-out

test: install
	$(BIN)/python -m pytest -q

bench: install
	$(BIN)/slosh bench --dims 3

clean:
	rm -rf $(VENV) demo-out
