# `make test` and `make demo` set everything up on a fresh machine (a .venv with every dependency and the
# Rust extension built in release mode), then run.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.deps-installed

.PHONY: setup build test test-quick lint rust-test demo bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install "maturin>=1.7,<2"
	# Dependencies only (the project itself is built by `maturin develop` below).
	$(PY) -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; print('\n'.join(p['dependencies'] + p['optional-dependencies']['dev']))" > $(VENV)/requirements.txt
	$(PY) -m pip install -r $(VENV)/requirements.txt
	# Editable install of the package itself (entry points; the extension is rebuilt by `build`).
	$(VENV)/bin/maturin develop --release
	touch $(STAMP)

setup: $(STAMP)

build: setup
	$(VENV)/bin/maturin develop --release --skip-install --quiet

rust-test:
	cargo fmt --all -- --check
	cargo clippy --all-targets --all-features -- -D warnings
	cargo test --release --quiet

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: build rust-test lint
	$(PY) -m pytest -q

# Skips the tests marked slow (long learning runs); CI runs everything through `make test`.
test-quick: build
	$(PY) -m pytest -q -m "not slow"

demo: build
	$(VENV)/bin/phirl demo

bench: build
	$(PY) benches/bench_core.py

clean:
	rm -rf $(VENV) target
