# Prefect deployment configuration for a process work pool (an alternative to `seil serve`, which
# serves the same deployments from one process). From the repository root:
#   prefect work-pool create seil --type process
#   prefect deploy --prefect-file deploy/prefect.yaml --all
#   prefect worker start --pool seil            # as many as you have machines (one per machine)
# Every worker must see the same artifact root: a folder at the same path on every machine (NFS or
# another shared mount). Object-store URLs (s3://...) work for single trajectory stores, not yet
# for runs: `seil evolve --root s3://...` refuses one.
name: seil
prefect-version: 3.9.4

pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $SEIL_REPO }}"   # the checkout on the worker machine

deployments:
  - name: evolve
    entrypoint: flows/evolve.py:evolve
    description: A SEIL evolution; parameters are the run config (configs/*.yaml).
    parameters:
      name: nightly
      root: artifacts          # relative to $SEIL_REPO; with several workers, a path on the shared mount
      config:                  # a run config (seil_core/config.py), sections nested
        suite: libero_object
        obs: state
        demos: {shots: 1}
        policy: {preset: cpu}
    work_pool:
      name: seil
      job_variables:
        env:
          MUJOCO_GL: egl
          OMP_NUM_THREADS: "1"
    schedules:
      - cron: "0 2 * * *"
        active: false          # switch on in the UI to evolve nightly
  - name: eval
    entrypoint: flows/serve.py:eval_flow
    work_pool:
      name: seil
  - name: demos
    entrypoint: flows/serve.py:demos_flow
    work_pool:
      name: seil
