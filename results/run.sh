#!/usr/bin/env bash
# The exact commands behind results/: the CPU-scale sweeps in priority order (each step one seed of
# one sweep), then each sweep's records copied here (sweep.json, every run's summary.json, config
# and evaluation JSONs) and its report written from those copies. Every sweep resumes: re-running
# this script skips finished runs and finishes the rest. Stages that runs share (same config,
# inputs and code) are computed once under artifacts/ and copied.
#
#   seil report results/sweeps/SWEEP      re-makes a committed report from the committed records
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/env.sh

collect() {  # collect SWEEP: the sweep's records from artifacts/ into results/
  .venv/bin/python - "$1" <<'PY'
import json, shutil, sys
from pathlib import Path
from flows.sweep import finished, load_sweep
sweep = json.loads(Path(f"artifacts/sweeps/{sys.argv[1]}/sweep.json").read_text())
configs = {r.run: r.config for r in load_sweep(sweep["config_path"])[1]}
out = Path(f"results/sweeps/{sweep['name']}")
out.mkdir(parents=True, exist_ok=True)
for entry in sweep["runs"]:
    src, dst = Path(entry["run_dir"]), Path("results/runs") / entry["run"]
    entry["run_dir"] = str(dst)
    shutil.rmtree(dst, ignore_errors=True)  # a copy made by other code must not outlive its run
    if not finished(src, configs[entry["run"]]):  # by this config and the current stage code
        if entry["status"] == "finished":
            entry["status"] = "not finished by the current stage code"
        continue
    entry["status"] = "finished"
    for f in [src / "summary.json", src / "config.yaml", *sorted(src.glob("round-*/eval-*.json"))]:
        (dst / f.relative_to(src)).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, dst / f.relative_to(src))
(out / "sweep.json").write_text(json.dumps(sweep, indent=1) + "\n")
PY
}

step() {  # step SWEEP SEED
  .venv/bin/seil sweep --config "configs/sweeps/$1.yaml" --seed "$2" || true  # a failed run is listed, not fatal
  collect "$1"
  .venv/bin/seil report "results/sweeps/$1" > /dev/null
}

# Table I first (re-made after the gripper snap, commit 90e419b), then the ablations (their committed
# records were made before it, at commit a9694d8: re-running them here recomputes them). The schemes
# go before the components: they share round 0's recorded rollouts with Table I's libero_object
# 1-shot seed 0, so each row costs one selection, one training and one evaluation.
step cpu-table1 0
step cpu-table1 1
step cpu-table1 2
step cpu-schemes 0
step cpu-components 0
