"""Imported first by every bench script (`python bench/NAME.py`), before anything of the project.

Run as a script, a bench's folder is sys.path[0]: this puts the repository root first (the
project's packages are found whatever a bench script is called; the simulator bench was once
bench/envs.py and shadowed `envs`) and the folder last (still there, so that spawned worker
processes, which re-run the script's imports with this sys.path, find this module). It
also keeps MuJoCo/torch to one thread per process (simulation runs in worker processes) and sets
the headless renderer, unless the caller set them.
"""

import os
import sys

_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [os.path.dirname(_here), *(p for p in sys.path if os.path.abspath(p or ".") != _here), _here]
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
