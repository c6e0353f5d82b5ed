# vortex-gym — `make help` lists the targets. Every target installs what it needs itself.
SHELL := /bin/bash
.DEFAULT_GOAL := help

CARGO   ?= cargo
PYTHON  ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
# One build profile for tests, examples and benchmarks-by-hand: release (the filter and
# gramian tests simulate whole missions), so artifacts are built once.
PROFILE := --release
# cargo-nextest when present, plain cargo test otherwise.
NEXTEST := $(shell $(CARGO) nextest --version >/dev/null 2>&1 && echo yes)

.PHONY: help demo test lint fmt fmt-check clippy rust-test doc-test examples-smoke bench venv fig2 clean

help: ## List the targets
	@grep -E '^[a-zA-Z0-9_-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-15s %s\n", $$1, $$2}'

demo: venv ## The main job: simulate the paper's Fig. 2, print |c_k| every 50 s, write out/fig2.{json,png}
	$(CARGO) run $(PROFILE) --locked -p env_core --example fig2 -- --out out/fig2.json
	$(VPY) examples/plot_fig2.py out/fig2.json out/fig2.png

test: lint rust-test doc-test examples-smoke ## Every test: fmt, clippy, Rust tests, doctests, examples
	@echo "make test: all passed"

lint: fmt-check clippy ## cargo fmt --check and clippy -D warnings

fmt: ## Format all Rust code
	$(CARGO) fmt --all

fmt-check:
	$(CARGO) fmt --all -- --check

clippy:
	$(CARGO) clippy --locked --workspace --all-targets -- -D warnings

rust-test: ## Rust unit and integration tests (release profile)
ifeq ($(NEXTEST),yes)
	$(CARGO) nextest run --locked --workspace $(PROFILE) --no-fail-fast
else
	$(CARGO) test --locked --workspace $(PROFILE) --no-fail-fast
endif

doc-test:
	$(CARGO) test --locked --workspace $(PROFILE) --doc

examples-smoke: venv ## Run every example briefly and plot its output (into target/smoke)
	mkdir -p target/smoke
	$(CARGO) run $(PROFILE) --locked -p env_core --example fig2 -- --duration 100 --out target/smoke/fig2.json > /dev/null
	$(VPY) examples/plot_fig2.py target/smoke/fig2.json target/smoke/fig2.png

bench: ## Criterion benchmarks of the workspace
	$(CARGO) bench --locked --workspace

fig2: demo ## Alias of demo until the Python package exists

venv: $(VENV)/.installed ## Python virtualenv with requirements.txt

$(VENV)/.installed: requirements.txt
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	touch $@

clean: ## Remove build outputs, out/ and the virtualenv
	$(CARGO) clean
	rm -rf out $(VENV)
