# Prefect deployments of the AssemLM pipeline (flows/pipeline.py) on a process work pool.
# `make serve` starts a local server, creates the pool, runs `prefect deploy --all` and a
# worker; then:  . .serve/env && prefect deployment run 'assemlm-pipeline/tiny' --watch
name: assemlm
prefect-version: 3.9.1

build: null
push: null

# The worker runs flows in the workspace that served them (make serve exports ASSEMLM_ROOT).
pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $ASSEMLM_ROOT }}"

deployments:
  - name: tiny
    description: The whole pipeline on the tiny profile (params.yaml as committed; 2 CPU cores).
    entrypoint: flows/pipeline.py:pipeline
    parameters:
      profile: tiny
    work_pool:
      name: assemlm-process
  - name: paper
    description: The paper's sizes (profiles/paper.yaml merged over params.yaml; GPU machines).
    entrypoint: flows/pipeline.py:pipeline
    parameters:
      profile: paper
    work_pool:
      name: assemlm-process
  - name: twin
    description: 'The real-task twin alone (sim.twin.methods on every task, 30 seeds); pass profile and overrides, e.g. {"sim.twin.methods": ["oracle"]}.'
    entrypoint: flows/pipeline.py:pipeline
    parameters:
      profile: small
      stages: [twin]
    work_pool:
      name: assemlm-process
  - name: replay
    description: Robot recordings under logs.dir (real_logs, the twin's included) replayed into success tables, FK checks and re-inference.
    entrypoint: flows/pipeline.py:pipeline
    parameters:
      stages: [replay]
    work_pool:
      name: assemlm-process
