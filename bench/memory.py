"""Memory of a simulator worker process: where its resident set goes, stage by stage, what each
remedy saves, and a real evaluation worker sampled while it runs, all measured in one run.

    python bench/memory.py [--suite libero_object --tasks 0 1 2 3 --episodes 1 --horizon 40]
                           [--variants baseline,free-xml,...] [--real baseline,remedied]
                           [--ckpt CKPT | --train-steps 5] [--out bench/out/memory.json]

Probe (one process per variant, started like a WorkerPool worker: spawned, one thread per library,
MUJOCO_GL set): the process goes through the stages of a worker's life in the order a real one
meets them (bare interpreter; import the env layer; import seil_core.rollout, which unpickling a
job's episode function does; build and reset task 0's env (state mode); import torch; load the
policy; N episodes of task 0; then each further task's env built and its N episodes; finally the
language encoder, which today's worker never loads, as a what-if). After each stage it stops and
this process reads its /proc/<pid>/status (VmRSS, RssAnon, RssFile, RssShmem, VmHWM) and
/proc/<pid>/smaps_rollup (Pss, Pss_Anon; USS = Private_Clean + Private_Dirty). Envs are kept in an
LRU like the pool's (`keep`: WorkerPool's max_envs_per_worker, 2 today).

Variants apply one remedy each (or a combination) inside the probe, by options and monkeypatches,
never by editing the project: see VARIANTS. Real worker (`--real`): `seil_core.evaluate.evaluate`
with 1 worker, every task of --tasks, --episodes each at --horizon, its worker's /proc files
sampled every 0.2 s; 'remedied' runs it with the proposed changes patched into the worker.

The policy is a real `cpu`-preset checkpoint trained here for --train-steps steps on a synthetic
pool carrying the tasks' real names and instructions (its competence does not matter), unless
--ckpt gives one. MB = 2**20 bytes. The machine may be shared: the load average is printed.
"""

from __future__ import annotations

import argparse  # noqa: E402
import ctypes  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

import _setup  # noqa: F401  (first: the repository on sys.path, one thread per process)

# Nothing heavier is imported at the top: a spawned probe re-imports this file first, and its
# "bare interpreter" stage must be a bare interpreter.

SUITE = "libero_object"
STATUS_KEYS = ("VmRSS", "RssAnon", "RssFile", "RssShmem", "VmHWM", "VmSwap", "Threads")
ROLLUP_KEYS = ("Pss", "Pss_Anon", "Pss_File", "Private_Clean", "Private_Dirty")
OPTS_ENV = "SEIL_BENCH_MEMORY_OPTS"  # remedies for a patched pool worker (JSON)

# Each variant: the options its probe runs with. keep: envs a worker keeps (LRU);
# free_xml: mj_freeLastXML after each env is built (MuJoCo keeps the last parsed XML model, with
# every decoded texture and mesh, for mj_saveLastXML); trim: glibc malloc_trim(0) after each stage
# and env close; arena_max: MALLOC_ARENA_MAX for the process; torch1: torch.set_num_threads(1) and
# set_num_interop_threads(1) at import; textures=False: file textures replaced by 4x4 flat ones
# before compiling (physics unchanged, renders change: state-mode jobs that never render only);
# start: spawn (the pool's) or fork from this process after it imported the env layer and torch;
# render: a last stage rendering first_frame(128) (the GL context a rollout worker builds).
BASE = dict(
    keep=2, free_xml=False, trim=False, arena_max=None, torch1=False, textures=True, start="spawn", render=False
)
VARIANTS = {
    "baseline": {},
    "all-envs": dict(keep=99),
    "one-env": dict(keep=1),
    "trim": dict(trim=True),
    "free-xml": dict(free_xml=True),
    "free-xml+trim": dict(free_xml=True, trim=True),
    "arena2": dict(arena_max=2),
    "torch1": dict(torch1=True),
    "no-textures": dict(textures=False),
    "fork": dict(start="fork"),
    "proposed": dict(keep=1, free_xml=True, trim=True),
    "proposed+no-textures": dict(keep=1, free_xml=True, trim=True, textures=False),
    "proposed+render": dict(keep=1, free_xml=True, trim=True, render=True),
}
REAL = {
    "baseline": {},
    "remedied": dict(keep=1, free_xml=True, trim=True),
    "remedied+no-textures": dict(keep=1, free_xml=True, trim=True, textures=False),
}


# ----- reading a process's memory ------------------------------------------------------------
def read_memory(pid: int | str = "self") -> dict:
    """MB figures of a process from /proc (Threads: a count): VmRSS, RssAnon, RssFile, RssShmem,
    VmHWM (peak RSS), VmSwap; Pss, Pss_Anon, Pss_File; USS (private pages)."""
    out: dict = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            key, _, value = line.partition(":")
            if key in STATUS_KEYS:
                n = int(value.split()[0])
                out[key] = n if key == "Threads" else n / 1024
    with open(f"/proc/{pid}/smaps_rollup") as f:
        for line in f:
            key, _, value = line.partition(":")
            if key in ROLLUP_KEYS:
                out[key] = int(value.split()[0]) / 1024
    out["USS"] = out.pop("Private_Clean", 0.0) + out.pop("Private_Dirty", 0.0)
    return out


def mapped_libraries(pid: int | str, names=("libtorch", "tokenizers", "llvmlite", "cv2", "libEGL", "dri")) -> dict:
    """Which of some telling shared libraries the process has mapped, with their resident MB
    (from /proc/<pid>/smaps: what a heavy import left in a worker)."""
    found: dict[str, float] = {}
    current = None
    try:
        with open(f"/proc/{pid}/smaps") as f:
            for line in f:
                fields = line.split()
                if "-" in fields[0] and len(fields) >= 5 and not fields[0].endswith(":"):
                    path = fields[5] if len(fields) >= 6 else ""
                    current = next((n for n in names if n in os.path.basename(path) or f"/{n}/" in path), None)
                elif current is not None and fields[0] == "Rss:":
                    found[current] = found.get(current, 0.0) + int(fields[1]) / 1024
    except OSError:
        pass
    return {k: round(v, 1) for k, v in found.items()}


# ----- remedies, applied inside a worker ---------------------------------------------------------
_LIBC = None


def malloc_trim() -> None:
    global _LIBC
    if _LIBC is None:
        _LIBC = ctypes.CDLL("libc.so.6")
    _LIBC.malloc_trim(0)


def malloc_info() -> dict:
    """glibc's own account (mallinfo2, MB): heap bytes in use, free in the heap, mmapped."""

    class MallInfo2(ctypes.Structure):
        _fields_ = [
            (n, ctypes.c_size_t)
            for n in "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split()
        ]

    libc = ctypes.CDLL("libc.so.6")
    libc.mallinfo2.restype = MallInfo2
    m = libc.mallinfo2()
    return {"heap_in_use": m.uordblks / 2**20, "heap_free": m.fordblks / 2**20, "mmapped": m.hblkhd / 2**20}


def free_last_xml() -> None:
    """MuJoCo's mj_freeLastXML (not in its Python bindings): from_xml_string keeps the parsed
    model (mjCModel: decoded textures, meshes) for mj_saveLastXML until the next XML load."""
    import glob

    import mujoco

    (lib,) = glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*"))
    ctypes.CDLL(lib).mj_freeLastXML()


def strip_textures(xml: str) -> str:
    """The model XML with every file texture replaced by a 4x4 flat grey one (same names, so
    materials still resolve). Textures play no part in physics."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml)
    for tex in root.iter("texture"):
        if any(k.startswith("file") for k in tex.attrib):
            keep = {k: v for k, v in tex.attrib.items() if k in ("name", "type")}
            tex.attrib.clear()
            tex.attrib.update(keep, builtin="flat", width="4", height="4", rgb1="0.6 0.6 0.6", rgb2="0.6 0.6 0.6")
    return ET.tostring(root, encoding="unicode")


def apply_remedies(opts: dict) -> None:
    """Patch the freshly started worker's modules with the options' remedies (none edits a file)."""
    import envs.libero_env as libero_env

    if opts.get("free_xml") or opts.get("trim") or not opts.get("textures", True):
        original_init = libero_env.LiberoEnv.__init__
        original_close = libero_env.LiberoEnv.close
        if not opts.get("textures", True):
            libero_env.import_robosuite()
            from robosuite.utils import binding_utils

            compile_xml = binding_utils.MjSim.from_xml_string.__func__
            binding_utils.MjSim.from_xml_string = classmethod(lambda cls, xml: compile_xml(cls, strip_textures(xml)))

        def init(self, *a, **kw):
            original_init(self, *a, **kw)
            if opts.get("free_xml"):
                free_last_xml()
            if opts.get("trim"):
                malloc_trim()

        def close(self):
            original_close(self)
            if opts.get("trim"):
                import gc

                gc.collect()
                malloc_trim()

        libero_env.LiberoEnv.__init__ = init
        libero_env.LiberoEnv.close = close
    if opts.get("torch1"):
        import torch

        torch.set_num_threads(1)
        try:
            torch.set_num_interop_threads(1)
        except RuntimeError:
            pass


def patched_worker_main(conn, episode_fn, max_envs):
    """envs.workers._worker_main with the remedies of $SEIL_BENCH_MEMORY_OPTS applied first."""
    opts = json.loads(os.environ.get(OPTS_ENV, "{}"))
    apply_remedies(opts)
    from envs.workers import _worker_main

    _worker_main(conn, episode_fn, opts.get("keep", max_envs))


# ----- the staged probe ---------------------------------------------------------------------
def probe_main(conn, opts: dict, ckpt: str, tasks: list[int], episodes: int, horizon: int) -> None:
    """Child side: run the stages, stopping after each until the parent has read /proc."""

    def stage(name: str, **extra) -> None:
        if opts.get("trim"):
            malloc_trim()
        conn.send(("stage", name, {"modules": len(sys.modules), **malloc_info(), **extra}))
        conn.recv()

    try:
        stage("bare interpreter")
        import collections

        import numpy as np  # noqa: F401

        import envs.workers  # noqa: F401
        from envs.libero_env import import_robosuite, make

        import_robosuite()
        from libero.libero.envs.env_wrapper import ControlEnv  # noqa: F401  (what LiberoEnv imports)

        stage("import envs (mujoco, robosuite, LIBERO)")
        from envs.workers import Job
        from seil_core.rollout import EpisodeSpec, policy_episode

        stage("import seil_core.rollout (the episode fn)")
        apply_remedies({**opts, "torch1": False})  # torch's own remedy at its import below
        envs: collections.OrderedDict = collections.OrderedDict()

        def env_for(task):
            if task not in envs:
                while len(envs) >= opts["keep"]:
                    envs.popitem(last=False)[1].close()
                envs[task] = make(SUITE, task, obs="state")
            envs.move_to_end(task)
            return envs[task]

        env_for(tasks[0]).reset(0)
        stage(f"env of task {tasks[0]} built + reset (state)", envs_alive=len(envs))
        import torch

        if opts.get("torch1"):
            apply_remedies({"torch1": True})
        stage("import torch", torch_threads=torch.get_num_threads())
        from seil_core.actors import ActorSpec, load_runner

        mtime = os.stat(ckpt).st_mtime_ns
        load_runner(ckpt, False, mtime)
        stage("policy loaded (cpu preset)")
        spec = EpisodeSpec(ActorSpec(ckpt, False, mtime), horizon=horizon, record=False)
        steps = 0

        def run_task(task):
            nonlocal steps
            for j in range(episodes):
                steps += policy_episode(env_for(task), Job(SUITE, task, init_state=j, payload=spec))["steps"]

        run_task(tasks[0])
        stage(f"{episodes} episode(s) of task {tasks[0]}", steps=steps)
        for task in tasks[1:]:
            env_for(task)
            run_task(task)
            stage(f"+ env of task {task} built, {episodes} episode(s)", envs_alive=len(envs), steps=steps)
        if opts.get("render"):
            env_for(tasks[-1]).first_frame(128)
            stage("+ first_frame(128) rendered (EGL context, as a rollout worker)")
        from envs.suites import get_task
        from seil_core.language import embed_instructions

        embed_instructions([get_task(SUITE, t).instruction for t in tasks])
        stage("+ language encoder (MiniLM; not loaded by today's worker)")
        for env in envs.values():
            env.close()
        conn.send(("done", None, {}))
    except BaseException:
        import traceback

        conn.send(("error", traceback.format_exc(), {}))


def texture_check_main(conn, ckpt: str, task: int, horizon: int) -> None:
    """Child side: the same E_aug policy episode on the env as built and on one compiled without
    file textures; whether every recorded observation and action is bit-identical."""
    try:
        import numpy as np

        from envs.eaug import EAug
        from envs.libero_env import make
        from envs.workers import Job
        from seil_core.actors import ActorSpec
        from seil_core.rollout import EpisodeSpec, policy_episode

        spec = EpisodeSpec(ActorSpec(ckpt, False, os.stat(ckpt).st_mtime_ns), horizon=horizon, record=True)
        job = Job(SUITE, task, init_state=0, eaug=EAug(), seed=1, payload=spec)
        out = {}
        for textured in (True, False):
            if not textured:
                apply_remedies({"textures": False})
            env = make(SUITE, task)
            v = policy_episode(env, job)
            out[textured] = (v, env._model.nbuffer / 2**20, env._model.ntex)
            env.close()
        (a, mb_a, _), (b, mb_b, _) = out[True], out[False]
        same = (a["steps"], a["success"], a["reset_info"]) == (b["steps"], b["success"], b["reset_info"]) and all(
            np.array_equal(a["data"][k], b["data"][k]) for k in a["data"]
        )
        conn.send(
            ("done", {"identical": same, "steps": a["steps"], "model_MB": mb_a, "model_MB_no_textures": mb_b}, {})
        )
    except BaseException:
        import traceback

        conn.send(("error", traceback.format_exc(), {}))


def run_texture_check(ckpt: str, task: int, horizon: int) -> dict:
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    conn, child = ctx.Pipe()
    proc = ctx.Process(target=texture_check_main, args=(child, ckpt, task, horizon), daemon=True)
    proc.start()
    child.close()
    kind, what, _ = conn.recv()
    proc.join(30)
    if kind == "error":
        raise RuntimeError(f"texture check failed:\n{what}")
    print(
        f"  [texture check] task {task}, {what['steps']} steps with E_aug: identical {what['identical']}; "
        f"model {what['model_MB']:.0f} MB, without file textures {what['model_MB_no_textures']:.0f} MB",
        flush=True,
    )
    return what


def run_probe(name: str, opts: dict, ckpt: str, tasks: list[int], episodes: int, horizon: int) -> list[dict]:
    import multiprocessing as mp

    from envs.workers import WORKER_ENV, _environ

    opts = {**BASE, **opts}
    env = {**WORKER_ENV, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env["PYOPENGL_PLATFORM"] = env["MUJOCO_GL"]
    if opts["arena_max"]:
        env["MALLOC_ARENA_MAX"] = str(opts["arena_max"])
    if opts["start"] == "fork":
        # what a forking pool's parent would hold: the env layer and torch, imported before forking
        import torch  # noqa: F401

        from envs.libero_env import import_robosuite

        import_robosuite()
        import seil_core.rollout  # noqa: F401
    ctx = mp.get_context(opts["start"])
    conn, child = ctx.Pipe()
    proc = ctx.Process(target=probe_main, args=(child, opts, ckpt, tasks, episodes, horizon), daemon=True)
    t0 = time.perf_counter()
    with _environ(env):
        proc.start()
    child.close()
    rows = []
    try:
        while True:
            kind, what, extra = conn.recv()
            if kind == "error":
                raise RuntimeError(f"probe {name} failed:\n{what}")
            if kind == "done":
                break
            row = {"stage": what, **read_memory(proc.pid), **extra, "t": round(time.perf_counter() - t0, 1)}
            if what.startswith("+ language") or what.startswith("policy"):
                row["libraries"] = mapped_libraries(proc.pid)
            rows.append(row)
            print(
                f"  [{name}] {what}: RSS {row['VmRSS']:.0f} anon {row['RssAnon']:.0f} "
                f"PSS {row['Pss']:.0f} MB ({row['t']} s)",
                flush=True,
            )
            conn.send(True)
    finally:
        proc.join(30)
        if proc.is_alive():
            proc.kill()
            proc.join(5)
    return rows


# ----- the real evaluation worker -------------------------------------------------------------
def run_real(name: str, opts: dict, ckpt: str, tasks: list[int], episodes: int, horizon: int) -> dict:
    """seil_core.evaluate.evaluate with one worker; its /proc sampled every 0.2 s while it runs."""
    import envs.workers as workers
    from envs.workers import WorkerPool
    from seil_core.evaluate import evaluate
    from seil_core.rollout import policy_episode

    # 'baseline' is the project's code as it is (the pool's own defaults, nothing patched)
    pool_kw = {"max_envs_per_worker": opts["keep"]} if "keep" in opts else {}
    patched = bool(opts)
    opts = {**BASE, **opts}
    original = workers._worker_main
    if patched:
        os.environ[OPTS_ENV] = json.dumps(opts)
        workers._worker_main = patched_worker_main  # picklable by reference: this file is __mp_main__
    samples: list[dict] = []
    done = {"episodes": 0}
    stop = threading.Event()
    pool = WorkerPool(1, policy_episode, **pool_kw)

    def sample():
        while not stop.is_set():
            for w in list(pool._workers):
                try:
                    samples.append({**read_memory(w.process.pid), "episodes": done["episodes"]})
                except (OSError, ValueError, TypeError):
                    pass
            stop.wait(0.2)

    sampler = threading.Thread(target=sample, daemon=True)
    t0 = time.perf_counter()
    try:
        sampler.start()
        with pool:
            r = evaluate(
                ckpt,
                SUITE,
                tasks=tasks,
                episodes=episodes,
                horizon=horizon,
                pool=pool,
                progress=lambda d, t, o: done.update(episodes=d),
            )
            (w,) = pool._workers
            final = {**read_memory(w.process.pid), "episodes": done["episodes"]}
            libraries = mapped_libraries(w.process.pid)
        stop.set()
        sampler.join()
    finally:
        stop.set()
        workers._worker_main = original
        os.environ.pop(OPTS_ENV, None)
    peak = max(samples + [final], key=lambda s: s["VmRSS"])
    lost = sum(e["lost"] for e in r["episodes"])
    print(
        f"  [real {name}] {len(r['episodes'])} episodes ({lost} lost), {r['env_steps']} steps, "
        f"{time.perf_counter() - t0:.0f} s: final RSS {final['VmRSS']:.0f} anon {final['RssAnon']:.0f} "
        f"PSS {final['Pss']:.0f} MB; peak sample RSS {peak['VmRSS']:.0f}, VmHWM {final['VmHWM']:.0f} MB",
        flush=True,
    )
    return {
        "options": opts,
        "episodes": len(r["episodes"]),
        "lost": lost,
        "env_steps": r["env_steps"],
        "final": final,
        "peak_sample": peak,
        "libraries": libraries,
        "samples": samples,
    }


# ----- a checkpoint to load -------------------------------------------------------------------
def make_checkpoint(workdir: str, tasks: list[int], steps: int, suite: str = SUITE) -> str:
    """A `cpu`-preset policy trained `steps` steps on a synthetic state pool that carries the
    tasks' real names and instructions (so resolve_policy accepts it for `suite`)."""
    import numpy as np

    from envs.libero_env import object_states_size
    from envs.suites import get_task
    from seil_core.store import Episode, EpisodeMeta, TrajectoryStore
    from seil_core.train import train

    dim = object_states_size(suite)
    store = TrajectoryStore.create(os.path.join(workdir, "pool.zarr"))
    episodes = []
    for task in tasks:
        spec = get_task(suite, task)
        rng = np.random.default_rng(task)
        T = 60
        data = {
            "joint_states": rng.normal(size=(T, 7)).astype(np.float32),
            "gripper_states": rng.normal(size=(T, 2)).astype(np.float32),
            "ee_states": rng.normal(size=(T, 6)).astype(np.float32),
            "object_states": rng.normal(size=(T, dim)).astype(np.float32),
            "action": np.tanh(rng.normal(size=(T, 7))).astype(np.float32),
        }
        meta = EpisodeMeta(
            task_index=spec.index,
            task_name=spec.name,
            instruction=spec.instruction,
            source="expert",
            success=True,
            extra={"suite": suite},
        )
        episodes.append(Episode(data=data, meta=meta))
    store.append_many(episodes)
    store.finalize()
    return str(train(store.path, os.path.join(workdir, "policy"), preset="cpu", steps=steps, progress=False))


# ----- report -----------------------------------------------------------------------------------
def print_tables(probes: dict, real: dict, saved: dict | None = None) -> None:
    for name, rows in probes.items():
        options = saved[name]["options"] if saved else {**BASE, **VARIANTS[name]}
        print(f"\n### {name}: {json.dumps(options)}\n")
        print("| stage | RSS | anon | file | PSS | USS | heap in use | heap free | threads |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for r in rows:
            print(
                f"| {r['stage']} | {r['VmRSS']:.0f} | {r['RssAnon']:.0f} | {r['RssFile']:.0f} | {r['Pss']:.0f} "
                f"| {r['USS']:.0f} | {r['heap_in_use']:.0f} | {r['heap_free']:.0f} | {r['Threads']} |"
            )
    if probes:
        print("\n### Variants: the worker after every task's episodes (before the encoder what-if)\n")
        print("| variant | RSS | anon | PSS | USS | VmHWM | vs baseline RSS |")
        print("|---|---:|---:|---:|---:|---:|---:|")
        base = probes.get("baseline")
        ref = _last_worker_row(base)["VmRSS"] if base else None
        for name, rows in probes.items():
            r = _last_worker_row(rows)
            delta = f"{r['VmRSS'] - ref:+.0f}" if ref is not None else ""
            print(
                f"| {name} | {r['VmRSS']:.0f} | {r['RssAnon']:.0f} | {r['Pss']:.0f} | {r['USS']:.0f} "
                f"| {r['VmHWM']:.0f} | {delta} |"
            )
    if real:
        print("\n### Real evaluation worker (seil_core.evaluate, 1 worker)\n")
        print("| run | final RSS | anon | file | PSS | USS | peak sample RSS | VmHWM | libraries mapped (RSS MB) |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---|")
        for name, r in real.items():
            f, p = r["final"], r["peak_sample"]
            print(
                f"| {name} | {f['VmRSS']:.0f} | {f['RssAnon']:.0f} | {f['RssFile']:.0f} | {f['Pss']:.0f} "
                f"| {f['USS']:.0f} | {p['VmRSS']:.0f} | {f['VmHWM']:.0f} | {r['libraries']} |"
            )


def _last_worker_row(rows: list[dict]) -> dict:
    return [r for r in rows if not r["stage"].startswith("+ language")][-1]


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="variants (options over "
        + json.dumps(BASE)
        + "):\n"
        + "\n".join(f"  {n}: {json.dumps(o)}" for n, o in VARIANTS.items()),
    )
    ap.add_argument("--tasks", type=int, nargs="+", default=[0, 1, 2, 3], help="libero_object task indices")
    ap.add_argument("--episodes", type=int, default=1, help="episodes per task (probe and real worker)")
    ap.add_argument("--horizon", type=int, default=40, help="policy steps per episode (short: memory, not success)")
    ap.add_argument(
        "--variants",
        default="baseline,free-xml+trim,proposed",
        help="comma-separated probe variants ('' for none; 'all' for every one): " + ", ".join(VARIANTS),
    )
    ap.add_argument(
        "--real", default="baseline,remedied", help="comma-separated real-worker runs ('' for none): baseline, remedied"
    )
    ap.add_argument(
        "--check-textures",
        action="store_true",
        help="also check that an env compiled without file textures steps bit-identically (task 0)",
    )
    ap.add_argument("--ckpt", help="a policy checkpoint of the suite (default: train a tiny one here)")
    ap.add_argument("--train-steps", type=int, default=5, help="training steps of the checkpoint made here")
    ap.add_argument(
        "--workdir", help="make the checkpoint here and reuse it on later runs (default: a temporary folder)"
    )
    ap.add_argument("--out", default="bench/out/memory.json", help="write the figures as JSON here ('' for none)")
    ap.add_argument("--merge", action="store_true", help="add to the JSON already at --out instead of replacing it")
    ap.add_argument("--report", action="store_true", help="run nothing: print the tables of the JSON at --out")
    args = ap.parse_args(argv)
    if args.report:
        with open(args.out) as f:
            old = json.load(f)
        print_tables({n: v["stages"] for n, v in old["variants"].items()}, old["real"], old["variants"])
        return old
    variants = list(VARIANTS) if args.variants == "all" else [v for v in args.variants.split(",") if v]
    reals = [v for v in args.real.split(",") if v]
    unknown = [v for v in variants if v not in VARIANTS] + [v for v in reals if v not in REAL]
    if unknown:
        ap.error(f"unknown variant(s) {', '.join(unknown)}; probe: {', '.join(VARIANTS)}; real: {', '.join(REAL)}")

    import tempfile

    with tempfile.TemporaryDirectory(prefix="seil-bench-memory-") as tmp:
        ckpt = args.ckpt
        if ckpt is None:
            workdir = args.workdir or tmp
            made = os.path.join(workdir, "policy", "checkpoint-latest.pt")
            ckpt = (
                made
                if args.workdir and os.path.exists(made)
                else make_checkpoint(workdir, args.tasks, args.train_steps)
            )
        print(f"checkpoint {ckpt}; parent RSS {read_memory()['VmRSS']:.0f} MB", flush=True)
        probes, real = {}, {}
        # fork last: it imports the env layer into this process, which spawned probes never see anyway
        for name in sorted(variants, key=lambda v: VARIANTS[v].get("start") == "fork"):
            probes[name] = run_probe(name, VARIANTS[name], ckpt, args.tasks, args.episodes, args.horizon)
        textures = run_texture_check(ckpt, args.tasks[0], args.horizon) if args.check_textures else None
        for name in reals:
            real[name] = run_real(name, REAL[name], ckpt, args.tasks, args.episodes, args.horizon)
    load = os.getloadavg()
    print(
        f"\n{SUITE} tasks {args.tasks}, {args.episodes} episode(s) each, horizon {args.horizon}; MB; "
        f"{os.cpu_count()} cores, load average {load[0]:.1f} at the end."
    )
    print_tables(probes, real)
    import subprocess

    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    out = {
        "commit": commit,
        "suite": SUITE,
        "tasks": args.tasks,
        "episodes": args.episodes,
        "horizon": args.horizon,
        "variants": {n: {"options": {**BASE, **VARIANTS[n]}, "stages": probes[n]} for n in probes},
        "real": real,
        "texture_check": textures,
        "cpu_count": os.cpu_count(),
        "loadavg": load,
    }
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        if args.merge and os.path.exists(args.out):
            with open(args.out) as f:
                old = json.load(f)
            old["variants"].update(out["variants"])
            for n in out["variants"]:
                out["variants"][n]["commit"] = commit
            for n in out["real"]:
                out["real"][n]["commit"] = commit
            old["variants"].update(out["variants"])
            old["real"].update(out["real"])
            out = {**out, "variants": old["variants"], "real": old["real"]}
            out["texture_check"] = textures or old.get("texture_check")
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
