# `make test` and `make demo` set everything up on a fresh machine (a .venv with every dependency and the
# Rust extension built in release mode), then run.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.deps-installed

.PHONY: setup build test test-quick lint rust-test demo bench clean worktree benchmark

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

# A benchmark grid runs from a git worktree at its commit, so that code changed meanwhile cannot reach it:
# `make worktree NAME=tune-mh COMMIT=<sha>` checks the commit out under .worktrees/NAME and builds the Rust
# extension from that checkout's own sources, beside this checkout's .venv; then
# `cd .worktrees/NAME && PYTHONPATH=$PWD ../../.venv/bin/phirl sweep <grid> --out <folder>` runs its code.
worktree: setup
	@test -n "$(NAME)" -a -n "$(COMMIT)" || { echo "usage: make worktree NAME=<name> COMMIT=<commit>"; exit 2; }
	test -d .worktrees/$(NAME) || git worktree add --detach .worktrees/$(NAME) $(COMMIT)
	cd .worktrees/$(NAME) && CARGO_TARGET_DIR=$(CURDIR)/target/worktrees \
		$(CURDIR)/$(VENV)/bin/maturin build --release --quiet --out $(CURDIR)/target/worktrees/$(NAME)
	$(PY) -c "import glob, zipfile; w = zipfile.ZipFile(sorted(glob.glob('target/worktrees/$(NAME)/*.whl'))[-1]); \
		so = next(n for n in w.namelist() if n.endswith('.so')); \
		open('.worktrees/$(NAME)/' + so, 'wb').write(w.read(so))"
	cd .worktrees/$(NAME) && PYTHONPATH=$(CURDIR)/.worktrees/$(NAME) $(CURDIR)/$(PY) -c \
		"import phirl_gym; print('worktree ready:', phirl_gym.__file__)"

# `make benchmark GRID=lift_mh/tune COMMIT=<sha>`: results/benchmark/GRID/grid.toml from a worktree at its
# commit, in the background, into results/benchmark/GRID (the log: .worktrees/<GRID with - for />.log).
# A rerun resumes: finished cells are kept, the data are drawn again from the grid's seeds if gone.
benchmark:
	@test -n "$(GRID)" -a -n "$(COMMIT)" || { echo "usage: make benchmark GRID=<folder> COMMIT=<commit>"; exit 2; }
	$(MAKE) worktree NAME=$(subst /,-,$(GRID)) COMMIT=$(COMMIT)
	cd .worktrees/$(subst /,-,$(GRID)) && PYTHONUNBUFFERED=1 PYTHONPATH=$$PWD nohup \
		$(CURDIR)/$(VENV)/bin/phirl sweep results/benchmark/$(GRID)/grid.toml \
		--out $(CURDIR)/results/benchmark/$(GRID) > $(CURDIR)/.worktrees/$(subst /,-,$(GRID)).log 2>&1 &
	@echo "running in the background; follow it with: tail -f .worktrees/$(subst /,-,$(GRID)).log"

clean:
	rm -rf $(VENV) target
