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
# One interpreter for pyo3's build script in cargo and maturin alike (no rebuild ping-pong).
export PYO3_PYTHON := $(CURDIR)/$(VPY)
# cargo-nextest when present, plain cargo test otherwise.
NEXTEST := $(shell $(CARGO) nextest --version >/dev/null 2>&1 && echo yes)
# The test hooks of env_core (Env::inject_fault) and env_server (ops __fault, __panic) for the
# mid-segment failure and panic tests.
TEST_FEATURES := --features env_core/fault-injection,env_server/fault-injection

.PHONY: formation-tables debug-stack-test bench-ab bench-remote bench-criterion fixtures bench-numpy bench-python figures study help demo test lint fmt fmt-check clippy rust-test doc-test examples-smoke py-test develop stubs bench venv fig2 clean

help: ## List the targets
	@grep -E '^[a-zA-Z0-9_-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-15s %s\n", $$1, $$2}'

demo: develop ## The main job: the paper mission with the planner via Python; out/mission.png
	$(VPY) examples/mission.py --out out/mission.png

test: lint rust-test debug-stack-test doc-test examples-smoke py-test ## Every test: fmt, clippy, Rust tests, doctests, examples, Python suite
	@echo "make test: all passed"

lint: fmt-check clippy ## cargo fmt --check and clippy -D warnings

fmt: ## Format all Rust code
	$(CARGO) fmt --all

fmt-check:
	$(CARGO) fmt --all -- --check

clippy: venv
	$(CARGO) clippy --locked --workspace --all-targets $(TEST_FEATURES) -- -D warnings

rust-test: venv ## Rust unit and integration tests (release profile)
ifeq ($(NEXTEST),yes)
	$(CARGO) nextest run --locked --workspace $(PROFILE) $(TEST_FEATURES) --no-fail-fast
else
	$(CARGO) test --locked --workspace $(PROFILE) $(TEST_FEATURES) --no-fail-fast
endif

doc-test:
	$(CARGO) test --locked --workspace $(PROFILE) --doc

debug-stack-test: ## The stack-depth regression test in an unoptimised build (the other tests run optimised)
	$(CARGO) test --locked -p env_core --test batch -- --exact stepping_fits_in_the_default_stack_of_a_spawned_thread

examples-smoke: venv ## Run every example briefly and plot its output (into target/smoke)
	mkdir -p target/smoke
	$(CARGO) run $(PROFILE) --locked -p env_core --example fig2 -- --duration 100 --out target/smoke/fig2.json > /dev/null
	$(VPY) examples/plot_fig2.py target/smoke/fig2.json target/smoke/fig2.png
	$(CARGO) run $(PROFILE) --locked -p baselines --example fig3 -- --out target/smoke/fig3.json > /dev/null
	$(VPY) examples/plot_fig3.py --json target/smoke/fig3.json --out target/smoke/fig3.png
	$(CARGO) run $(PROFILE) --locked -p baselines --example rollout -- --policy planner --seeds 0..1 --out target/smoke/rollout.jsonl > /dev/null
	$(CARGO) run $(PROFILE) --locked -p baselines --example formation_table -- --scenario adaptive --r-bins 2 --v-bins 1 --mu-bins 1 --truths-per-cell 2 --rho-grid 0,80 --radius-grid 10 --out target/smoke/table.json > /dev/null
	$(CARGO) run $(PROFILE) --locked -p baselines --example eig_spread -- --episodes 1 --decisions 0 --draws 2,4 --streams 2 > /dev/null
	$(CARGO) run $(PROFILE) --locked -p env_core --example bench_segment -- --repeats 1 --generic-steps 1 --planner-repeats 0 --out target/smoke/bench_segment.json > /dev/null
	$(CARGO) run $(PROFILE) --locked -p env_core --example bench_env -- --steps 2 --warmup 0 --overrides '{"t_opt": 0.1, "t_final": 1000.0}' > /dev/null
	$(CARGO) run $(PROFILE) --locked -p env_core --example bench_env -- --steps 2 --warmup 0 --repeats 2 --batch 2 --pair 1 --pin on --host-probe 1000 --overrides '{"t_opt": 0.1, "t_final": 1000.0}' > /dev/null
	$(CARGO) run $(PROFILE) --locked -p env_core --example host_probe -- --rounds 2 --iters 1000 > /dev/null

develop: venv ## Build the Python package (release) into .venv
	cd py_gym && VIRTUAL_ENV=$(CURDIR)/$(VENV) PATH=$(CURDIR)/$(VENV)/bin:$$PATH maturin develop --release --locked --quiet

py-test: develop ## The Python suite (tests/python), stubs checked by mypy's stubtest
	@# env_server for the remote tests, built as rust-test builds it (so no rebuild in between).
ifeq ($(NEXTEST),yes)
	$(CARGO) nextest run --no-run --locked --workspace $(PROFILE) $(TEST_FEATURES)
else
	$(CARGO) test --no-run --locked --workspace $(PROFILE) $(TEST_FEATURES)
endif
	cd tests/python && $(CURDIR)/$(VPY) -m pytest -q -W error::UserWarning .
	cd /tmp && $(CURDIR)/$(VPY) -m mypy.stubtest vortex_gym._core
	$(VPY) examples/mission.py --out target/smoke/mission.png > /dev/null

FIXTURES := tests/python/fixtures
fixtures: ## Regenerate the golden rollouts of tests/python/test_parity.py (Rust rollout example)
	mkdir -p $(FIXTURES)
	$(CARGO) run $(PROFILE) --locked -p baselines --example rollout -- --scenario paper --policy planner --seeds 0,1 --out $(FIXTURES)/rollout_paper_planner.jsonl > /dev/null
	$(CARGO) run $(PROFILE) --locked -p baselines --example rollout -- --scenario paper --policy fixed:30,10 --seeds 0,1 --out $(FIXTURES)/rollout_paper_fixed_30_10.jsonl > /dev/null

bench-python: develop ## Steps/s through Python vs the Rust env alone, and make_vec with 1, 2, 4, 8 envs (~30 s)
	$(VPY) examples/bench_python.py

bench-numpy: venv ## NumPy comparison of DESIGN.md: agreement checks, then Rust vs NumPy side by side (~25 s)
	$(VPY) benches/numpy_reference.py

bench: develop ## Every speed target in one run: criterion, NumPy (agreement first), Python/make_vec, cost growth; one table + bench/results.json (~5 min)
	$(VPY) benches/bench_all.py

bench-remote: develop ## Steps/s through an env_server against in-process (batch 1, 16; paper, cheap) and one round trip; bench/remote.json (~1 min)
	$(CARGO) build $(PROFILE) --locked -p env_server
	$(VPY) benches/bench_remote.py

bench-ab: ## Old revision against the working tree, side by side: planner sweep, segment, env step (make bench-ab OLD=5dace22)
	bash benches/ab_compare.sh $(OLD) 3

bench-criterion: ## All criterion benchmarks of the workspace
	$(CARGO) bench --locked --workspace

fig2: venv ## Fig. 2: out/fig2.{json,png}
	$(CARGO) run $(PROFILE) --locked -p env_core --example fig2 -- --out out/fig2.json
	$(VPY) examples/plot_fig2.py out/fig2.json out/fig2.png

figures: fig2 venv ## Figs. 2, 3, 5, 7, 8 under out/ (JSON + PNG)
	$(CARGO) run $(PROFILE) --locked -p baselines --example fig3
	$(VPY) examples/plot_fig3.py
	$(CARGO) run $(PROFILE) --locked -p baselines --example fig5
	$(VPY) examples/plot_fig5.py
	$(CARGO) run $(PROFILE) --locked -p baselines --example fig78
	$(VPY) examples/plot_fig78.py

# The benchmark's scenarios (`make study SCENARIOS=all` adds paper and random) and seeds.
SCENARIOS ?= adaptive,hard
STUDY_SEEDS ?= 50
study: develop ## The benchmark: every classical policy, trained agent and (adaptive) the oracle on held-out seeds: out/benchmark.{json,md,png}, bench/benchmark_summary.json
	$(CARGO) run $(PROFILE) --locked -p baselines --example scenario_study -- --scenario adaptive --seeds 2000000..$$((2000000 + $(STUDY_SEEDS))) --rho-grid 0:80:10 --radius-grid 5,10 --oracle-seeds 4 --no-planner --out out/scenario_study_adaptive_heldout.json
	$(VPY) examples/benchmark_policies.py --scenarios $(SCENARIOS) --seeds $(STUDY_SEEDS) --agents-everywhere --oracle adaptive=out/scenario_study_adaptive_heldout.json --summary bench/benchmark_summary.json --out out/benchmark.json

formation-tables: ## Rebuild the formation tables of the ce / bayes policies (baselines/tables/*.json, ~8 min)
	$(CARGO) run $(PROFILE) --locked -p baselines --example formation_table -- --scenario adaptive
	$(CARGO) run $(PROFILE) --locked -p baselines --example formation_table -- --scenario hard
	$(CARGO) run $(PROFILE) --locked -p baselines --example formation_table -- --scenario random --radius-grid 5,10,20,40

policy-study: ## The 20-seed paper-scenario policy study (Rust): out/policy_study.{json,md}
	$(CARGO) run $(PROFILE) --locked -p baselines --example policy_study

train: develop ## Train a PPO agent on the hard scenario (see vortex_gym.train; ARGS="..." adds options)
	$(VPY) examples/train_sb3.py $(ARGS)

venv: $(VENV)/.installed ## Python virtualenv with requirements.txt

$(VENV)/.installed: requirements.txt
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	touch $@

clean: ## Remove build outputs, out/ and the virtualenv
	$(CARGO) clean
	rm -rf out $(VENV)
