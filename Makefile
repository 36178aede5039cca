# `make test` and `make demo` set everything up on a fresh machine (a .venv with every dependency and the
# Rust extension built in release mode), then run.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.deps-installed

.PHONY: setup build test test-quick lint rust-test demo bench clean

# Measured on a fresh setup: 10.3 GiB at peak (pip's downloads beside what it installed), 7 GiB after.
SETUP_GIB := 10.5

$(STAMP): pyproject.toml
	@$(PYTHON) -c "import shutil, sys; free = shutil.disk_usage('.').free / 2**30; sys.exit(None if free >= $(SETUP_GIB) \
		else 'make: setting up $(VENV) needs $(SETUP_GIB) GiB of free disk here (torch and its CUDA libraries); %.1f GiB is free.' % free)"
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --no-cache-dir --upgrade pip
	$(PY) -m pip install --no-cache-dir "maturin>=1.7,<2"
	# Dependencies only (the project itself is built by `maturin develop` below).
	$(PY) -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; print('\n'.join(p['dependencies'] + p['optional-dependencies']['dev']))" > $(VENV)/requirements.txt
	# No pip cache: torch's CUDA wheels would keep another 3.5 GiB on disk after they are installed.
	$(PY) -m pip install --no-cache-dir -r $(VENV)/requirements.txt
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

# Two workers, one per core; a file's tests stay on one worker (the learning tests run two trainings at once).
test: build rust-test lint
	$(PY) -m pytest -q -n 2 --dist loadfile

# Skips the tests marked slow (long learning runs); CI runs everything through `make test`.
test-quick: build
	$(PY) -m pytest -q -m "not slow"

# The built-in sweep: PHIRL and AIRL on PointLift PH- and MH-like data, final policies, one report.
demo: build
	$(VENV)/bin/phirl sweep --out runs/demo

bench: build
	$(PY) benches/bench_core.py

clean:
	rm -rf $(VENV) target
