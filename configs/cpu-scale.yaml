# The run every CPU-scale sweep (configs/sweeps/cpu-*.yaml) starts from: what a 2-core CPU can do for
# the paper's tables within hours. The paper's protocol, scaled down where noted (results/README.md).
extends: demo.yaml
tasks: null              # all ten tasks of the suite
evolution:
  rounds: 1               # round 0 = the few-shot baseline, round 1 = one SEIL round (paper: up to 5)
rollout:
  per_model: 4            # per task per model (paper: 25)
selection:
  k: 4                    # kept per task (paper: 15)
eval:
  episodes: 10            # per task and view: official states 0-9 (LIBERO: 50); demos and rollouts start elsewhere
  eaug_magnitude: 0.03    # the robustness view: the same states plus offsets up to 3 cm
