"""`meshreducer batch` against the issue's goals, side by side in one run, printed as ratios.

    python bench/batch.py [--count 200] [--reduce-sample 20] [BIGMESH]

- A folder of `--count` models made by tools/make_batch_folder.py (seeded; kept in the bench cache).
- Throughput: the process pool with 2 workers against 1 worker (3 levels each, fresh outputs), in
  turn `--rounds` times, the best of each.
- Against separate processes: the batch with one level (--ratio 0.5, 2 workers) against one
  `meshreducer reduce` process per model, run one after another as a shell loop runs them. Only
  `--reduce-sample` of them are run (every k-th model, so each kind is in the sample in its share)
  and the time is scaled to the whole folder; the output says so.
- A second run over the unchanged folder against the first.
- Peak memory: four copies of the 898,752-triangle mesh (make_bigmesh.py), --jobs 2, 3 levels: the sum
  of the resident sets of the batch process and its workers, sampled every 20 ms.
- Dask: a LocalCluster of 2 workers (--backend dask) against the process pool, same folder, the best of
  `--rounds` runs against the pool's best.

Kernels are compiled (and the page cache warmed) by a small run first, which is not measured.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from _common import CACHE, ROOT, big_obj

sys.path.insert(0, str(ROOT / "tools"))

LEVELS = "0.5,0.25,0.1"


def _batch_command() -> list[str]:
    """`meshreducer batch` as a process: the command group once cli.py has it, else the group with it
    added the way cli.py's one line adds it."""
    from meshreducer.cli import main

    if "batch" in main.commands:
        return [sys.executable, "-m", "meshreducer", "batch"]
    code = "from meshreducer.cli import main; from meshreducer._cli_batch import batch; main.add_command(batch); main()"
    return [sys.executable, "-c", code, "batch"]


def _meshreducer() -> list[str]:
    """The `meshreducer` command as a user runs it (the console script beside this interpreter)."""
    script = Path(sys.executable).parent / "meshreducer"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "meshreducer"]


def _tree_rss(root: int) -> int:
    """Bytes resident in process `root` and all its descendants (from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    total, todo = 0, [root]
    page = os.sysconf("SC_PAGE_SIZE")
    while todo:
        pid = todo.pop()
        todo += children.get(pid, [])
        try:
            with open(f"/proc/{pid}/statm") as f:
                total += int(f.read().split()[1]) * page
        except (OSError, ValueError, IndexError):
            pass
    return total


CPU: dict[str, float] = {}  # label -> CPU seconds of a measured process tree (user + system)
WALL: dict[str, float] = {}  # label -> its wall seconds


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed(args: list[str], memory: bool = False, label: str | None = None) -> tuple[float, int]:
    """(wall seconds, peak resident bytes of the process tree when `memory`) of one process; its
    tree's CPU seconds (the workers are waited for by the batch process) go to CPU[label]."""
    cpu = _children_cpu()
    started = time.perf_counter()
    process = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peak = 0
    sampler = None
    if memory:
        done = threading.Event()

        def sample() -> None:
            nonlocal peak
            while not done.is_set():
                peak = max(peak, _tree_rss(process.pid))
                done.wait(0.02)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
    out, err = process.communicate()
    seconds = time.perf_counter() - started
    if label:
        CPU[label] = _children_cpu() - cpu
        WALL[label] = seconds
    if sampler is not None:
        done.set()
        sampler.join()
    if process.returncode != 0:
        raise SystemExit(f"{' '.join(args[:4])} ... failed ({process.returncode}):\n{out}\n{err}")
    return seconds, peak


_PARALLEL_WORK = (
    "import numpy as np\nx = np.random.default_rng(0).random(2_000_000)\nfor _ in range(60): np.sort(x)\n"
)


def machine_scaling() -> float:
    """The throughput of 2 processes over 1 on perfectly parallel work (numpy sorts, ~2.5 s each):
    what this machine's cores give at the moment. On this 2-vCPU VM it has read 1.53x and 1.92x
    within a minute of each other, so the pool's ratio is printed beside it."""

    def run(n: int) -> float:
        started = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", _PARALLEL_WORK]) for _ in range(n)]
        for p in procs:
            p.wait()
        return time.perf_counter() - started

    return 2 * run(1) / run(2)


def batch(src: Path, out: Path, *extra: str, memory: bool = False) -> tuple[float, int]:
    label = out.name if out.name not in CPU else f"{out.name}-again"
    return timed([*_batch_command(), str(src), "-o", str(out), "-q", *extra], memory=memory, label=label)


def folder(count: int, seed: int = 0) -> Path:
    """The benchmark folder, made once into the bench cache."""
    from make_batch_folder import make_folder

    target = CACHE / f"batch-folder-{count}-seed{seed}"
    done = target / ".complete"
    if not done.is_file():
        shutil.rmtree(target, ignore_errors=True)
        print(f"making {count} models in {target} ...", file=sys.stderr)
        make_folder(target, count, seed)
        done.write_text("")
    return target


PARTS = ("pool", "reduce", "second", "memory", "dask")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bigmesh", nargs="?")
    parser.add_argument("--count", type=int, default=200)
    parser.add_argument("--reduce-sample", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=2, help="1- and 2-worker runs, the best of each")
    parser.add_argument("--only", default=",".join(PARTS), help=f"a comma list of {', '.join(PARTS)}")
    args = parser.parse_args()
    parts = set(args.only.split(","))

    from meshreducer import batch as b

    src = folder(args.count)
    n = len(
        b.plan_batch([src], Path(tempfile.gettempdir()) / "unused", b.Settings((b.Level(ratio=0.5),))).models
    )
    scratch = Path(tempfile.mkdtemp(prefix="meshreducer-bench-batch-"))
    rows: list[tuple[str, str, str, str]] = []
    walls: dict[str, float] = {}
    notes: list[str] = []
    try:
        # compiles the kernels a first run needs (a model of each kind), not measured
        warm = [src / "characters" / f"{k}_000" for k in ("goblin", "dwarf", "creature")]
        warm.append(src / "props" / "cottage_000")
        cmd = [*_batch_command(), *[str(p) for p in warm if p.is_dir()], "-o", str(scratch / "warm"), "-q"]
        timed([*cmd, "--ratio", LEVELS, "-j", "1"])

        two = None
        if parts & {"pool", "second", "dask"}:
            walls["p2"], _ = two, _ = batch(src, scratch / "p2", "--ratio", LEVELS, "-j", "2")
        if "second" in parts:
            second, _ = batch(src, scratch / "p2", "--ratio", LEVELS, "-j", "2")
            rows.append(
                (
                    "second run, unchanged folder / first run",
                    f"{second:.2f} s vs {two:.1f} s",
                    f"{second / two:.1%}",
                    "<= 5%",
                )
            )
        if "pool" in parts:
            scaling = [machine_scaling()]
            # 1 and 2 workers in turn, `--rounds` times, the best of each: one round's pair can differ
            # by 15% on this VM (a 2-worker run of 18.1 s and one of 20.7 s in two runs of the bench)
            ones, twos = [], [two]
            for r in range(args.rounds):
                if r:
                    twos.append(batch(src, scratch / f"p2-{r}", "--ratio", LEVELS, "-j", "2")[0])
                    shutil.rmtree(scratch / f"p2-{r}")
                ones.append(batch(src, scratch / f"p1-{r}", "--ratio", LEVELS, "-j", "1")[0])
                shutil.rmtree(scratch / f"p1-{r}")
            walls["p1"] = one = min(ones)
            walls["p2"] = two = min(twos)
            scaling.append(machine_scaling())
            notes.append(
                "this machine, 2 processes of perfectly parallel work (numpy sorts) over 1, before and after: "
                + ", ".join(f"{x:.2f}x" for x in scaling)
            )
            rows.insert(
                0,
                (
                    f"process pool: 2 workers vs 1 (throughput, best of {args.rounds})",
                    f"{one:.1f} s vs {two:.1f} s",
                    f"{one / two:.2f}x",
                    ">= 1.8x",
                ),
            )
            if args.rounds > 1:
                notes.append(
                    "every round, 1 worker: " + ", ".join(f"{t:.1f}" for t in ones)
                    + " s; 2 workers: " + ", ".join(f"{t:.1f}" for t in twos) + " s"
                )  # fmt: skip
        if "dask" in parts:
            try:
                import distributed  # noqa: F401
            except ImportError:
                notes.append("Dask is not installed (pip install 'meshreducer[dask]'): its line is left out")
            else:
                # as many rounds as the pool's, the best of them: the pool's figure is a best of rounds
                dasks = []
                for r in range(args.rounds):
                    dasks.append(
                        batch(src, scratch / f"dask-{r}", "--ratio", LEVELS, "-j", "2", "--backend", "dask")[
                            0
                        ]
                    )
                    shutil.rmtree(scratch / f"dask-{r}")
                walls["dask"] = dask = min(dasks)
                rows.append(
                    (
                        f"Dask LocalCluster 2 workers / process pool (best of {args.rounds})",
                        f"{dask:.1f} s vs {two:.1f} s",
                        f"{dask / two:.2f}x",
                        "<= 1.3x",
                    )
                )
                if args.rounds > 1:
                    notes.append("every round, Dask: " + ", ".join(f"{t:.1f}" for t in dasks) + " s")
        if "reduce" in parts:
            walls["single"], _ = single, _ = batch(src, scratch / "single", "--ratio", "0.5", "-j", "2")
            plan = b.plan_batch([src], scratch / "unused", b.Settings((b.Level(ratio=0.5),)))
            step = max(1, len(plan.models) // args.reduce_sample)
            sample = plan.models[::step][: args.reduce_sample]
            (scratch / "reduce").mkdir()
            started = time.perf_counter()
            for i, m in enumerate(sample):
                anims = [x for a in m.animations for x in ("--anim", str(a.path))]
                target = scratch / "reduce" / f"{i:03d}{m.path.suffix.lower()}"
                timed(
                    [
                        *_meshreducer(),
                        "reduce",
                        str(m.path),
                        "-o",
                        str(target),
                        "--ratio",
                        "0.5",
                        "-q",
                        *anims,
                    ]
                )
            reduce_sample = time.perf_counter() - started
            reduce_all = reduce_sample * n / len(sample)
            rows.insert(
                min(1, len(rows)),
                (
                    f"batch --ratio 0.5 vs {n} `meshreducer reduce`",
                    f"{single:.1f} s vs {reduce_all:.0f} s*",
                    f"{reduce_all / single:.1f}x",
                    ">= 10x",
                ),
            )
            notes.append(
                f"* {len(sample)} of the {n} reduce processes were run one after another ({reduce_sample:.1f} s, "
                f"every {step}th model, with its animations) and the time scaled to {n}: "
                f"{len(sample) / reduce_sample:.2f} models/s"
            )
        if "memory" in parts:
            big = big_obj(args.bigmesh)
            heavy = scratch / "big"
            heavy.mkdir()
            for i in range(4):
                try:
                    os.link(big, heavy / f"big_{i}.obj")
                except OSError:
                    shutil.copyfile(big, heavy / f"big_{i}.obj")
            seconds, peak = batch(heavy, scratch / "big_out", "--ratio", LEVELS, "-j", "2", memory=True)
            rows.append(
                (
                    "peak memory, 4 x 900k triangles, --jobs 2",
                    f"{peak / 1e9:.2f} GB ({seconds:.0f} s)",
                    "",
                    "<= 2.5 GB",
                )
            )
    finally:
        shutil.rmtree(scratch, ignore_errors=True)

    print(f"meshreducer batch, {n} models ({src}), levels {LEVELS}; {len(os.sched_getaffinity(0))} cores")
    print(f"{'':52} {'measured':>24} {'ratio':>8}  goal")
    for name, measured, ratio, goal in rows:
        print(f"{name:52} {measured:>24} {ratio:>8}  {goal}")
    for note in notes:
        print(note)
    if walls:
        print(
            "CPU seconds of each run's process tree and CPU / wall (2.0: both cores busy with it; less: the "
            "cores were shared with other work): "
            + ", ".join(f"{k} {c:.0f} s ({c / WALL[k]:.2f})" for k, c in CPU.items())
        )
        rates = ", ".join(f"{k} {n / w:.2f}" for k, w in walls.items())
        print(f"models/s: {rates}; load average at the end: {', '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
