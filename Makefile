# AssemLM: every target installs what it needs first (idempotent), on a fresh machine too.
SHELL := /bin/bash
ROOT := $(abspath .)
VENV := $(ROOT)/.venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SERVE := $(ROOT)/.serve
PREFECT_PORT ?= 4200
MLFLOW_PORT ?= 5000
# DB=postgres: MLflow and Prefect on a PostgreSQL cluster in .serve/pg (Debian's server) on PG_PORT
DB ?= sqlite
PG_PORT ?= 5432
PG := $(PY) -m assemlm.postgres
ifeq ($(DB),postgres)
MLFLOW_STORE = $$($(PG) url $(SERVE)/pg --port $(PG_PORT) --databases mlflow)
PREFECT_DB = PREFECT_API_DATABASE_CONNECTION_URL=$$($(PG) url $(SERVE)/pg --port $(PG_PORT) --databases prefect --driver asyncpg)
else ifeq ($(DB),sqlite)
MLFLOW_STORE = sqlite:///$(ROOT)/.mlflow/mlflow.db
PREFECT_DB =
else
$(error DB=$(DB): expected sqlite or postgres)
endif

export PATH := $(VENV)/bin:$(PATH)
export PREFECT_HOME := $(ROOT)/.prefect
export PREFECT_SERVER_ANALYTICS_ENABLED := false
export PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS := 120
export DO_NOT_TRACK := 1

.PHONY: setup run test lint format serve stop dvc-yaml bench clean-venv

setup: $(STAMP)

# torch first (the CPU wheel on disk), then the locked rest with torch pinned so pip never
# swaps in a CUDA build, then the project itself (editable, no dependency resolution).
$(STAMP): requirements.lock constraints.txt pyproject.toml
	test -x $(PY) || python3.11 -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -r requirements.lock -c constraints.txt
	$(PY) -m pip install --quiet --no-deps -e .
	$(PY) -m pip check
	touch $(STAMP)

# The main job: the whole pipeline on the embedded default (the tiny profile).
run: setup
	dvc repro
	@echo; cat reports/eval/tables.md; echo; cat reports/verify/tables.md; echo; cat reports/sim/tables.md

# Two workers, each test file on one (its module fixtures are built once), torch and BLAS on
# one thread per worker (two threads each would oversubscribe the two cores). Files run in
# the order tests/conftest.py gives them (not xdist's by test count): the file that builds the
# shared end-to-end workspace first, the files that copy it last. A worker that crashes
# (tests/watchdog.py ends a hung one) is replaced once: xdist reruns its file, and a hang
# that persists must not run the suite out of CI's time.
TEST_WORKERS ?= 2
test: setup
	OMP_NUM_THREADS=1 $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder --max-worker-restart 1

# ruff (settings in pyproject.toml): the whole tree lint-clean and formatted.
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: setup
	$(VENV)/bin/ruff check --fix .
	$(VENV)/bin/ruff format .

dvc-yaml: setup
	assemlm dvc-yaml

bench: setup
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

# Local Prefect server + process work pool worker + MLflow UI on 127.0.0.1, in the
# background; their PIDs go to .serve/*.pid and `make stop` stops exactly those.
serve: setup
	@mkdir -p $(SERVE) $(ROOT)/.mlflow/artifacts
	@echo "export PATH=$(VENV)/bin:\$$PATH PREFECT_HOME=$(PREFECT_HOME) PREFECT_API_URL=http://127.0.0.1:$(PREFECT_PORT)/api ASSEMLM_ROOT=$(ROOT) PREFECT_SERVER_ANALYTICS_ENABLED=false$(if $(filter postgres,$(DB)), MLFLOW_TRACKING_URI=$(MLFLOW_STORE))" > $(SERVE)/env
	@. $(SERVE)/env; \
	if [ -f $(SERVE)/prefect-server.pid ] && kill -0 $$(cat $(SERVE)/prefect-server.pid) 2>/dev/null; then echo "already serving (make stop first)"; exit 0; fi; \
	if [ $(DB) = postgres ]; then $(PG) start $(SERVE)/pg --port $(PG_PORT) --databases mlflow prefect || exit 1; fi; \
	$(PREFECT_DB) setsid prefect server start --host 127.0.0.1 --port $(PREFECT_PORT) > $(SERVE)/prefect-server.log 2>&1 & echo $$! > $(SERVE)/prefect-server.pid; \
	setsid mlflow server --host 127.0.0.1 --port $(MLFLOW_PORT) --workers 1 \
	  --backend-store-uri $(MLFLOW_STORE) \
	  --default-artifact-root file://$(ROOT)/.mlflow/artifacts > $(SERVE)/mlflow.log 2>&1 & echo $$! > $(SERVE)/mlflow.pid; \
	for i in $$(seq 120); do curl -sf http://127.0.0.1:$(PREFECT_PORT)/api/health >/dev/null && break; sleep 1; done; \
	curl -sf http://127.0.0.1:$(PREFECT_PORT)/api/health >/dev/null || { echo "Prefect server did not start: see $(SERVE)/prefect-server.log"; exit 1; }; \
	prefect work-pool inspect assemlm-process >/dev/null 2>&1 || prefect work-pool create assemlm-process --type process >/dev/null; \
	prefect --no-prompt deploy --all > $(SERVE)/deploy.log 2>&1 || { cat $(SERVE)/deploy.log; exit 1; }; \
	PREFECT_WORKER_QUERY_SECONDS=2 setsid prefect worker start --pool assemlm-process --type process > $(SERVE)/worker.log 2>&1 & echo $$! > $(SERVE)/worker.pid; \
	echo "Prefect UI: http://127.0.0.1:$(PREFECT_PORT)   MLflow UI: http://127.0.0.1:$(MLFLOW_PORT)"; \
	echo "Run:  . .serve/env && prefect deployment run 'assemlm-pipeline/tiny' --watch"

stop:
	@for f in $(SERVE)/worker.pid $(SERVE)/mlflow.pid $(SERVE)/prefect-server.pid; do \
	  [ -f $$f ] || continue; pid=$$(cat $$f); \
	  kill -TERM -- -$$pid 2>/dev/null || kill -TERM $$pid 2>/dev/null || true; \
	  for i in $$(seq 20); do kill -0 $$pid 2>/dev/null || break; sleep 0.5; done; \
	  kill -KILL -- -$$pid 2>/dev/null || true; rm -f $$f; echo "stopped $$(basename $$f .pid) ($$pid)"; \
	done; \
	if [ -f $(SERVE)/pg/data/postmaster.pid ]; then $(PG) stop $(SERVE)/pg && echo "stopped postgres"; fi
