"""`meshreducer batch`: discovery, the content-keyed cache and manifest, the pools (processes and Dask),
failures (bad files, crashing workers), a SIGKILL and resume, and the HTML report in Chromium.

The folders are small (corpus goblin, dwarf, cottage and the built-in sample, two levels), so that a
run takes a few seconds once the kernels are compiled.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from html.parser import HTMLParser
from pathlib import Path

import pytest

from conftest import ROOT, stderr_lines
from meshreducer import batch as b
from meshreducer.cli import main as cli_main

LEVELS = "0.5,0.2"
_REGISTERED = "batch" in cli_main.commands  # by cli.py itself (before a test here adds it)
TIMING = {"seconds", "finished_ns"}  # what differs between two runs of the same work


def _copy_tree(src: Path, dst: Path, folder_times: bool = False) -> None:
    """A writable copy (the corpus is read-only, and shutil.copytree copies folder modes too); with
    `folder_times`, the folders keep their modification times (a model's record watches the folder
    where a texture it names is missing)."""
    for path in sorted(src.rglob("*")):
        target = dst / path.relative_to(src)
        if path.is_dir():
            target.mkdir(parents=True, exist_ok=True)
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, target)
    if folder_times:
        for path in sorted([src, *src.rglob("*")], reverse=True):
            if path.is_dir():
                st = path.stat()
                os.utime(dst / path.relative_to(src), ns=(st.st_atime_ns, st.st_mtime_ns))


def _make_source(corpus: Path, dst: Path) -> Path:
    from meshreducer import sample

    for name in ("source-goblin", "goldsrc-dwarf", "obj-cottage"):
        _copy_tree(corpus / name, dst / name)
    sample.write(dst / "creature")
    return dst


@pytest.fixture
def source(corpus: Path, tmp_path: Path) -> Path:
    return _make_source(corpus, tmp_path / "src")


@pytest.fixture(scope="module")
def clean(corpus: Path, tmp_path_factory) -> tuple[Path, Path]:
    """(a source folder, the OUT of one clean `meshreducer batch` of it with two workers); not to be
    changed by tests (`_clone` gives a copy)."""
    folder = tmp_path_factory.mktemp("clean")
    src, out = _make_source(corpus, folder / "src"), folder / "out"
    r = _cli(str(src), "-o", str(out), "--ratio", LEVELS, "-j", "2", env=_env())
    assert r.returncode == 0, r.stderr
    return src, out


def _clone(clean: tuple[Path, Path], dst: Path) -> tuple[Path, Path]:
    """A copy of the clean source and its OUT, as if the run had been made there."""
    src, out = dst / "src", dst / "out"
    _copy_tree(clean[0], src, folder_times=True)
    _copy_tree(clean[1], out)
    return src, out


def _settings(**kw) -> b.Settings:
    levels = tuple(b.Level(ratio=float(r)) for r in LEVELS.split(","))
    return b.Settings(levels, **kw)


def _outputs(out: Path) -> dict[str, str]:
    """Every file the batch wrote below OUT (not its state folder nor the manifest), by content."""
    found = {}
    for path in sorted(out.rglob("*")):
        rel = path.relative_to(out)
        if path.is_file() and rel.parts[0] != b.STATE_FOLDER and rel.name != b.MANIFEST:
            found[rel.as_posix()] = hashlib.sha256(path.read_bytes()).hexdigest()
    return found


def _without(value, keys: set[str]):
    if isinstance(value, dict):
        return {k: _without(v, keys) for k, v in value.items() if k not in keys}
    if isinstance(value, list):
        return [_without(v, keys) for v in value]
    return value


def _manifest(out: Path, copied: bool = False) -> list[str]:
    """The manifest's records less their timings, in a stable order; of a `copied` source, also
    less what a copy changes (the inputs' stat, the folder named in warnings)."""
    lines = (out / b.MANIFEST).read_text(encoding="utf-8").splitlines()
    drop = TIMING | {"stat", "warnings"} if copied else TIMING
    return sorted(json.dumps(_without(json.loads(line), drop), sort_keys=True) for line in lines)


def _cli(*args: str, env: dict | None = None, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(_command(*args), capture_output=True, text=True, env=env, timeout=300, **kw)


def _command(*args: str) -> list[str]:
    """`meshreducer batch ...` as a process: the installed command group once it has `batch`, else
    the group with it added (what cli.py's one line does)."""
    if _REGISTERED:
        return [sys.executable, "-m", "meshreducer", "batch", *args]
    code = "from meshreducer.cli import main; from meshreducer._cli_batch import batch; main.add_command(batch); main()"
    return [sys.executable, "-c", code, "batch", *args]


def _env(**extra: str) -> dict:
    env = dict(os.environ)
    env.pop(b.CRASH_HOOK, None)
    env.pop(b.DELAY_HOOK, None)
    env.update(extra)
    return env


# ------------------------------------------------------------------------------------------- discovery


def test_qc_names_bodies_and_sequences(tmp_path: Path) -> None:
    (tmp_path / "anims").mkdir()
    for name in ("ref.smd", "Body2.SMD", "anims/walk.smd", "anims/run.smd", "idle.smd"):
        (tmp_path / name).write_text("version 1\n")
    (tmp_path / "model.qc").write_text(
        """// a comment naming "gone.smd"
$modelname "x/model.mdl"
$body studio "ref"
$bodygroup arms { studio "body2.smd" blank }
/* $sequence hidden "gone" */
$sequence idle "idle" fps 15 loop
$cd "anims"
$animation a_run "run.smd" fps 24
$sequence walk { "walk" fps 30 }
$sequence run a_run
$sequence missing "nothere"
"""
    )
    qc = b.parse_qc(tmp_path / "model.qc")
    assert [p.name for p in qc.bodies] == ["ref.smd", "Body2.SMD"]
    assert [(p.relative_to(tmp_path).as_posix(), fps) for p, fps in qc.sequences] == [
        ("idle.smd", 15.0),
        ("anims/walk.smd", 30.0),
        ("anims/run.smd", 24.0),
    ]
    assert len(qc.missing) == 1 and "nothere" in qc.missing[0]


def test_plan_tells_models_from_animations_and_attaches_them(source: Path, tmp_path: Path) -> None:
    # The dwarf's folder gets a .qc (its run at 12 fps); the goblin's keeps bone matching, and an
    # animation of the dwarf's skeleton beside the goblin matches no model there.
    (source / "goldsrc-dwarf" / "dwarf.qc").write_text('$body body "ref"\n$sequence run "run" fps 12\n')
    shutil.copyfile(source / "goldsrc-dwarf" / "run.SMD", source / "source-goblin" / "dwarf_run.smd")
    plan = b.plan_batch([source], tmp_path / "out", _settings())
    models = {m.id: m for m in plan.models}
    assert sorted(models) == [
        "creature/creature.smd",
        "goldsrc-dwarf/ref.SMD",
        "obj-cottage/cottage.obj",
        "source-goblin/Goblin_Reference.smd",
    ]
    goblin = models["source-goblin/Goblin_Reference.smd"]
    assert [(a.path.name, a.via) for a in goblin.animations] == [("Goblin_Anim.smd", "bones")]
    dwarf = models["goldsrc-dwarf/ref.SMD"]
    assert [(a.path.name, a.fps, a.via) for a in dwarf.animations] == [
        ("run.SMD", 12.0, "goldsrc-dwarf/dwarf.qc")
    ]
    assert [a.name for a in plan.unattached] == ["dwarf_run.smd"]
    assert models["obj-cottage/cottage.obj"].animations == []
    assert [o.path.as_posix() for o in dwarf.outputs] == [
        "goldsrc-dwarf/ref_lod1.smd",
        "goldsrc-dwarf/ref_lod2.smd",
    ]


def test_one_file_as_source_takes_the_animations_beside_it(corpus: Path, tmp_path: Path) -> None:
    plan = b.plan_batch([corpus / "source-goblin" / "Goblin_Reference.smd"], tmp_path / "out", _settings())
    assert [m.id for m in plan.models] == ["Goblin_Reference.smd"]
    assert [a.path.name for a in plan.models[0].animations] == ["Goblin_Anim.smd"]
    assert plan.unattached == []


def test_an_output_folder_inside_the_source_is_not_walked(corpus: Path, tmp_path: Path) -> None:
    _copy_tree(corpus / "source-goblin", tmp_path / "src")
    _copy_tree(corpus / "source-goblin", tmp_path / "src" / "lods")  # as if an earlier run wrote there
    plan = b.plan_batch([tmp_path / "src"], tmp_path / "src" / "lods", _settings())
    assert [m.id for m in plan.models] == ["Goblin_Reference.smd"]


def test_two_models_of_one_name_in_a_folder_write_apart(corpus: Path, tmp_path: Path) -> None:
    (tmp_path / "src").mkdir()
    shutil.copyfile(corpus / "source-goblin" / "Goblin_Reference.smd", tmp_path / "src" / "prop.smd")
    shutil.copyfile(corpus / "obj-cottage" / "cottage.obj", tmp_path / "src" / "prop.obj")
    plan = b.plan_batch([tmp_path / "src"], tmp_path / "out", _settings(formats=("smd",)))
    names = [o.path.as_posix() for m in plan.models for o in m.outputs]
    assert names == ["prop_obj_lod1.smd", "prop_obj_lod2.smd", "prop_smd_lod1.smd", "prop_smd_lod2.smd"]


def test_one_batch_at_a_time_writes_into_a_folder(corpus: Path, tmp_path: Path) -> None:
    plan = b.plan_batch([corpus / "source-goblin"], tmp_path / "out", _settings())
    with b._locked(tmp_path / "out"), pytest.raises(b.BatchUsageError, match="another batch"):
        b.run_batch(plan)


def test_dry_run_prints_the_plan_and_writes_nothing(source: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    r = _cli(str(source), "-o", str(out), "--ratio", LEVELS, "--dry-run")
    assert r.returncode == 0, r.stderr
    assert "source-goblin/Goblin_Reference.smd (smd; animations: Goblin_Anim.smd (bones))" in r.stdout
    assert "make (new): goldsrc-dwarf/ref_lod1.smd, goldsrc-dwarf/ref_lod2.smd" in r.stdout
    assert "4 models: 4 to make, 0 unchanged" in r.stdout
    assert not out.exists()


def _in_process(*args: str):
    """The command group run in this process (wrong usage never reaches a worker)."""
    from click.testing import CliRunner

    from meshreducer._cli_batch import batch
    from meshreducer.cli import main

    main.add_command(batch)  # what cli.py does
    return CliRunner().invoke(main, ["batch", *args])


@pytest.mark.parametrize(
    "args, message",
    [
        (("--ratio", "0.5", "--triangles", "100"), "not both"),
        (
            ("--ratio", "0.5", "--levels", "2"),
            "--ratio/--triangles make plain reductions, --levels a LOD set",
        ),
        (("--triangles", "100", "--pixels", "2"), "--pixels a LOD set: not both"),
        (("--levels", "2", "--ratios", "0.5"), "give --levels or --ratios, not both"),
        (("--ratios", "0.5,0.6"), "ratios must fall"),
        (("--max-error", "0"), "max error must be > 0"),
        (("--measure",), "a LOD set is always measured"),
        (("--ratio", "1.5"), "ratio must be in (0, 1]"),
        (("--ratio", "half"), "'half' is not a number"),
        (("--ratio", "0.5", "--formats", "fbx"), "unknown format 'fbx'"),
        (("--ratio", "0.5", "--backend", "process", "--scheduler", "tcp://127.0.0.1:1"), "--scheduler"),
    ],
)
def test_wrong_usage_is_one_line_and_status_2(tmp_path: Path, args: tuple, message: str) -> None:
    (tmp_path / "src").mkdir()
    r = _in_process(str(tmp_path / "src"), "-o", str(tmp_path / "out"), *args)
    assert r.exit_code == 2, r.output
    lines = stderr_lines(r.stderr)
    assert len(lines) == 1 and message in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_dask_not_installed_is_a_usage_error(tmp_path: Path, monkeypatch) -> None:
    import importlib.util

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "distributed" else find_spec(name, *a)
    )
    (tmp_path / "src").mkdir()
    r = _in_process(str(tmp_path / "src"), "-o", str(tmp_path / "out"), "--ratio", "0.5", "--backend", "dask")
    assert r.exit_code == 2, r.output
    lines = stderr_lines(r.stderr)
    assert len(lines) == 1 and "needs Dask distributed: pip install 'meshreducer[dask]'" in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_output_folder_must_not_be_a_source(tmp_path: Path) -> None:
    (tmp_path / "src").mkdir()
    r = _in_process(str(tmp_path / "src"), "-o", str(tmp_path / "src"), "--ratio", "0.5")
    assert r.exit_code == 2 and "must not be a source folder" in r.stderr


def test_default_jobs_are_the_cores_this_process_may_use() -> None:
    assert b.default_jobs() == len(os.sched_getaffinity(0))


def test_a_worker_per_core_runs_on_a_core_of_its_own_and_fewer_move_freely() -> None:
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        pytest.skip("one core: nothing to pin")

    def affinities(jobs: int) -> list[list[int]]:
        with b.ProcessPool(jobs) as pool:
            pool.start()
            if jobs < len(cpus):
                time.sleep(1.0)  # a worker pins itself as it starts, before its imports (0.7 s)
            deadline = time.monotonic() + 15
            while True:
                seen = [sorted(os.sched_getaffinity(w.process.pid)) for w in pool.workers]
                if all(len(a) == 1 for a in seen) or time.monotonic() > deadline or jobs < len(cpus):
                    return seen
                time.sleep(0.02)

    assert sorted(a[0] for a in affinities(len(cpus))) == cpus
    assert affinities(len(cpus) - 1) == [cpus] * (len(cpus) - 1)


def _thread_cores() -> list[tuple[int, ...]]:
    """The cores each thread of this process may run on (a function for Dask workers to run)."""
    return sorted({tuple(sorted(os.sched_getaffinity(int(t)))) for t in os.listdir("/proc/self/task")})


def test_our_dask_cluster_of_a_worker_per_core_runs_each_on_a_core_of_its_own() -> None:
    pytest.importorskip("dask.distributed", reason="Dask is an optional extra")
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        pytest.skip("one core: nothing to pin")
    with b.DaskPool(len(cpus)) as pool:
        client = pool.client()
        threads = client.run(_thread_cores)
        task_thread = client.submit(_thread_cores, pure=False).result()
    assert sorted(cores for each in threads.values() for cores in each) == [(c,) for c in cpus]
    assert len(task_thread) == 1 and len(task_thread[0]) == 1


# ------------------------------------------------------------------------------------- pools and cache


def test_same_outputs_from_one_job_two_jobs_and_dask(clean: tuple[Path, Path], tmp_path: Path) -> None:
    source, two_jobs = clean
    expected = (_outputs(two_jobs), _manifest(two_jobs))
    files = expected[0]
    assert "source-goblin/Goblin_Reference_lod2.smd" in files and "source-goblin/goblin.jpg" in files
    assert "obj-cottage/cottage_lod1.mtl" in files and "creature/creature.png" in files
    assert len(expected[1]) == 4

    out = tmp_path / "one"
    result = b.run_batch(b.plan_batch([source], out, _settings()), jobs=1)
    assert result.count("made") == 4 and not result.failed, [o.reason for o in result.failed]
    assert (_outputs(out), _manifest(out)) == expected

    pytest.importorskip(
        "dask.distributed", reason="Dask is an optional extra: pip install 'meshreducer[dask]'"
    )
    out = tmp_path / "dask"  # a LocalCluster of two workers on 127.0.0.1
    result = b.run_batch(b.plan_batch([source], out, _settings()), jobs=2, backend="dask")
    assert result.count("made") == 4 and not result.failed, [o.reason for o in result.failed]
    assert (_outputs(out), _manifest(out)) == expected


def test_a_quiet_batch_on_dask_prints_nothing(source: Path, tmp_path: Path) -> None:
    # Dask's INFO lines about its cluster (33 of them) went through the CLI's handler
    pytest.importorskip("dask.distributed", reason="Dask is an optional extra")
    goblin = source / "source-goblin"
    r = _cli(str(goblin), "-o", str(tmp_path / "out"), "--ratio", "0.5", "--backend", "dask", "-j", "2", "-q")
    assert r.returncode == 0, r.stderr
    assert (r.stdout, r.stderr) == ("", "")
    assert (tmp_path / "out" / "Goblin_Reference_lod1.smd").is_file()


def test_dask_on_a_named_scheduler(source: Path, tmp_path: Path) -> None:
    distributed = pytest.importorskip("dask.distributed", reason="Dask is an optional extra")
    goblin = source / "source-goblin"
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        plan = b.plan_batch([goblin], tmp_path / "out", _settings())
        result = b.run_batch(plan, backend="dask", scheduler=cluster.scheduler_address)
    assert [o.status for o in result.outcomes] == ["made"]
    assert sorted(_outputs(tmp_path / "out")) == [
        "Goblin_Reference_lod1.smd",
        "Goblin_Reference_lod2.smd",
        "goblin.jpg",
    ]


def test_unchanged_models_are_skipped_and_force_makes_them_again(clean, tmp_path: Path) -> None:
    source, out = _clone(clean, tmp_path)
    lines = (out / b.MANIFEST).read_text().splitlines()
    again = b.run_batch(b.plan_batch([source], out, _settings()), jobs=2)
    assert again.count("skipped") == 4
    assert (out / b.MANIFEST).read_text().splitlines() == lines  # skipped models add no line
    other = b.plan_batch([source], out, _settings(method="shortest-edge"))
    assert {(j.action, j.reason) for j in b.decide(other, b.Manifest(out))} == {("make", "settings changed")}
    forced = b.run_batch(b.plan_batch([source], out, _settings()), jobs=2, force=True)
    assert forced.count("made") == 4
    assert _outputs(out) == _outputs(clean[1])
    # the manifest keeps every line until a run rewrites it with the last line of each model
    assert len((out / b.MANIFEST).read_text().splitlines()) == 8
    b.Manifest(out).compact()
    assert _manifest(out, copied=True) == _manifest(clean[1], copied=True)


def test_a_changed_texture_reruns_its_model_only(clean, tmp_path: Path) -> None:
    from PIL import Image

    source, out = _clone(clean, tmp_path)
    before = _outputs(out)
    texture = source / "creature" / "creature.png"
    image = Image.open(texture).convert("RGB")
    image.putpixel((3, 3), (255, 0, 255))
    image.save(texture)
    result = b.run_batch(b.plan_batch([source], out, _settings()), jobs=2)
    status = {o.model.id: o.status for o in result.outcomes}
    assert status == {
        "creature/creature.smd": "made",
        "goldsrc-dwarf/ref.SMD": "skipped",
        "obj-cottage/cottage.obj": "skipped",
        "source-goblin/Goblin_Reference.smd": "skipped",
    }
    assert next(o.reason for o in result.outcomes if o.status == "made") == "creature/creature.png changed"
    after = _outputs(out)
    # the copy beside the LODs is the new texture (replaced, not a creature_1.png beside the old one)
    assert (out / "creature" / "creature.png").read_bytes() == texture.read_bytes()
    assert sorted(after) == sorted(before)
    assert {k for k in after if after[k] != before[k]} == {"creature/creature.png"}


def test_a_changed_animation_or_a_new_one_reruns_its_model(clean, tmp_path: Path) -> None:
    source, out = _clone(clean, tmp_path)

    def actions() -> dict[str, tuple[str, str]]:
        plan = b.plan_batch([source], out, _settings())
        return {j.model.id: (j.action, j.reason) for j in b.decide(plan, b.Manifest(out))}

    assert {a for a, _ in actions().values()} == {"skip"}
    walk = source / "creature" / "creature_walk.smd"
    walk.write_text(walk.read_text() + "// edited\n")
    jobs = actions()
    assert jobs.pop("creature/creature.smd") == ("make", "creature/creature_walk.smd changed")
    assert {a for a, _ in jobs.values()} == {"skip"}
    shutil.copyfile(
        source / "source-goblin" / "Goblin_Anim.smd", source / "source-goblin" / "Goblin_Anim2.smd"
    )
    assert actions()["source-goblin/Goblin_Reference.smd"] == ("make", "animations changed")


# -------------------------------------------------------------------------------------------- failures


def _corrupt(source: Path) -> Path:
    """A copy of the goblin whose 40th vertex line has a word for a number."""
    bad = source / "broken" / "bad.smd"
    bad.parent.mkdir()
    lines = (source / "source-goblin" / "Goblin_Reference.smd").read_text().splitlines(keepends=True)
    tri = next(i for i, line in enumerate(lines) if line.strip() == "triangles")
    fields = lines[tri + 40].split()
    fields[2] = "oops"
    lines[tri + 40] = " ".join(fields) + "\n"
    bad.write_text("".join(lines))
    return bad


@pytest.fixture(scope="module")
def broken(corpus: Path, tmp_path_factory) -> dict:
    """One `meshreducer batch --keep-going --report` of the test folder with a corrupt SMD in it."""
    folder = tmp_path_factory.mktemp("broken")
    source = _make_source(corpus, folder / "src")
    bad = _corrupt(source)
    out, page = folder / "out", folder / "report.html"
    r = _cli(
        str(source), "-o", str(out), "--ratio", LEVELS, "-k", "-j", "2", "--report", str(page), env=_env()
    )
    return {"source": source, "bad": bad, "out": out, "page": page, "run": r}


def test_a_corrupt_file_among_good_ones(broken: dict) -> None:
    r, bad, out = broken["run"], broken["bad"], broken["out"]
    assert r.returncode == 1, (r.stdout, r.stderr)
    errors = [line for line in stderr_lines(r.stderr) if "error" in line]
    assert len(errors) == 1, r.stderr
    assert errors[0].startswith(f"meshreducer: error: {bad}:") and "bad number: 'oops'" in errors[0]
    assert "Traceback" not in r.stderr
    files = _outputs(out)
    for name in ("creature/creature_lod2.smd", "goldsrc-dwarf/ref_lod2.smd", "obj-cottage/cottage_lod2.obj"):
        assert name in files
    assert not any(k.startswith("broken/") for k in files)
    records = {
        json.loads(line)["model"]: json.loads(line) for line in (out / b.MANIFEST).read_text().splitlines()
    }
    assert records["broken/bad.smd"]["status"] == "failed" and "oops" in records["broken/bad.smd"]["error"]
    assert "5 models: 4 made, 0 unchanged, 1 failed" in r.stdout


def test_without_keep_going_nothing_starts_after_a_failure(broken: dict, tmp_path: Path) -> None:
    out = tmp_path / "out"
    r = _cli(str(broken["source"]), "-o", str(out), "--ratio", LEVELS, "-j", "1", env=_env())
    assert r.returncode == 1
    # broken/ sorts first: with one worker it is the first model, and no other is started after it
    assert "1 failed, 4 not started" in r.stdout, r.stdout
    assert len((out / b.MANIFEST).read_text().splitlines()) == 1


def test_a_crashing_worker_fails_only_its_model(clean, tmp_path: Path) -> None:
    source, out = clean[0], tmp_path / "out"
    env = _env(**{b.CRASH_HOOK: "ref.SMD"})
    r = _cli(str(source), "-o", str(out), "--ratio", LEVELS, "-k", "-j", "2", env=env)
    assert r.returncode == 1, (r.stdout, r.stderr)
    errors = [line for line in stderr_lines(r.stderr) if line.startswith("meshreducer: error:")]
    assert errors == [
        f"meshreducer: error: {source / 'goldsrc-dwarf' / 'ref.SMD'}: the worker process was killed by SIGABRT "
        "while making this model"
    ], r.stderr
    assert "4 models: 3 made, 0 unchanged, 1 failed" in r.stdout
    # the next run makes the failed model only
    jobs = {
        j.model.id: (j.action, j.reason)
        for j in b.decide(b.plan_batch([source], out, _settings()), b.Manifest(out))
    }
    assert jobs.pop("goldsrc-dwarf/ref.SMD") == ("make", "failed last time")
    assert {a for a, _ in jobs.values()} == {"skip"}


@pytest.mark.parametrize(
    "jobs",
    [
        pytest.param(2, id="handed-out"),  # 4 models on 2 workers: a model per thread from the batch
        pytest.param(1, id="queued"),  # more than 2 a thread: in the scheduler's queue, all at once
    ],
)
def test_a_crashing_dask_worker_fails_only_its_model(clean, tmp_path: Path, monkeypatch, jobs) -> None:
    # Dask's nanny restarts a worker that dies and the scheduler retries its task elsewhere; after
    # allowed-failures + 1 deaths the task fails with KilledWorker. The others must all be made, as
    # the pool makes them (a model queued on a worker that died is suspect to Dask too: each worker
    # holds only the model it runs, whether the batch or the scheduler holds the rest).
    pytest.importorskip(
        "dask.distributed", reason="Dask is an optional extra: pip install 'meshreducer[dask]'"
    )
    import dask

    source, out = clean[0], tmp_path / "out"
    monkeypatch.setenv(b.CRASH_HOOK, "ref.SMD")  # the workers the LocalCluster spawns inherit it
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):  # two deaths, not four: time
        result = b.run_batch(
            b.plan_batch([source], out, _settings()), jobs=jobs, backend="dask", keep_going=True
        )
    status = {o.model.id: o.status for o in result.outcomes}
    assert status == {
        "creature/creature.smd": "made",
        "goldsrc-dwarf/ref.SMD": "failed",
        "obj-cottage/cottage.obj": "made",
        "source-goblin/Goblin_Reference.smd": "made",
    }, [o.reason for o in result.failed]
    error = result.failed[0].record["error"]
    assert (
        error
        == f"{source / 'goldsrc-dwarf' / 'ref.SMD'}: the worker process died (a Dask worker on each of 2 tries) while making this model"
    )
    made, reference = _outputs(out), _outputs(clean[1])
    assert made == {k: v for k, v in reference.items() if not k.startswith("goldsrc-dwarf/")}


def test_a_killed_run_resumes_to_what_one_clean_run_gives(clean, tmp_path: Path) -> None:
    source, clean, killed = clean[0], clean[1], tmp_path / "killed"
    # slowed down (after each output a worker sleeps), killed with its workers once one model is done
    process = subprocess.Popen(
        _command(str(source), "-o", str(killed), "--ratio", LEVELS, "-j", "2"),
        env=_env(**{b.DELAY_HOOK: "0.4"}),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    manifest = killed / b.MANIFEST
    deadline = time.monotonic() + 120
    while not (manifest.is_file() and manifest.read_text().count("\n") >= 1):
        assert process.poll() is None, "the run ended before it could be killed"
        assert time.monotonic() < deadline
        time.sleep(0.02)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait()
    finished = manifest.read_text().count("\n")
    assert 1 <= finished < 4, "the kill came too late to test anything"
    # what the killed run left is whole: every file it wrote is the clean run's
    partial, reference = _outputs(killed), _outputs(clean)
    assert all(reference.get(name) == digest for name, digest in partial.items())
    r = _cli(str(source), "-o", str(killed), "--ratio", LEVELS, "-j", "2", "-v", env=_env())
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("unchanged ") == finished and r.stdout.count("made ") == 4 - finished
    assert _outputs(killed) == reference
    assert _manifest(killed) == _manifest(clean)
    leftovers = [p for p in killed.rglob(".*.tmp")]
    assert leftovers == [], leftovers


# ------------------------------------------------------------------------------------ LOD sets


LOD_ARGS = ("--levels", "2", "--frames", "4")


class _Cells(HTMLParser):
    """The report's table cells per model section: {model id: [[cell text, ...] per row]}."""

    def __init__(self) -> None:
        super().__init__()
        self.models: dict[str, list[list[str]]] = {}
        self.model: str | None = None
        self.cell: list[str] | None = None

    def handle_starttag(self, tag, attrs) -> None:
        attrs = dict(attrs)
        if tag == "section" and "data-model" in attrs:
            self.model = attrs["data-model"]
            self.models[self.model] = []
        elif tag == "tr" and self.model is not None:
            self.models[self.model].append([])
        elif tag in ("td", "th") and self.model is not None:
            self.cell = []

    def handle_endtag(self, tag) -> None:
        if tag in ("td", "th") and self.cell is not None:
            self.models[self.model][-1].append("".join(self.cell).strip())
            self.cell = None
        elif tag == "section":
            self.model = None

    def handle_data(self, data) -> None:
        if self.cell is not None:
            self.cell.append(data)


@pytest.fixture(scope="module")
def lod_run(corpus: Path, tmp_path_factory) -> dict:
    """`meshreducer batch --levels 2 --frames 4 --report` over the goblin (Source) and the dwarf
    (GoldSrc), and `meshreducer lod` with the same options on each."""
    folder = tmp_path_factory.mktemp("lodset")
    src, out, page = folder / "src", folder / "out", folder / "report.html"
    for name in ("source-goblin", "goldsrc-dwarf"):
        _copy_tree(corpus / name, src / name)
    r = _cli(str(src), "-o", str(out), *LOD_ARGS, "-j", "2", "--report", str(page), "-v", env=_env())
    assert r.returncode == 0, r.stderr
    sets = {}
    for name, ref, anim in (("goblin", "source-goblin/Goblin_Reference.smd", "source-goblin/Goblin_Anim.smd"),
                            ("dwarf", "goldsrc-dwarf/ref.SMD", "goldsrc-dwarf/run.SMD")):  # fmt: skip
        sets[name] = folder / f"lod-{name}"
        lod = subprocess.run(
            [sys.executable, "-m", "meshreducer", "lod", str(src / ref), "--anim", str(src / anim),
             "-o", str(sets[name]), *LOD_ARGS, "-q"],
            capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert lod.returncode == 0, lod.stderr
    return {"src": src, "out": out, "page": page, "run": r, "sets": sets}


def test_lod_options_give_the_set_meshreducer_lod_gives(lod_run: dict) -> None:
    out, sets = lod_run["out"], lod_run["sets"]
    records = {
        json.loads(line)["model"]: json.loads(line) for line in (out / b.MANIFEST).read_text().splitlines()
    }
    for model_id, name, qc in (
        ("source-goblin/Goblin_Reference.smd", "goblin", "Goblin_Reference_lod.qc"),
        ("goldsrc-dwarf/ref.SMD", "dwarf", None),
    ):
        folder = Path(model_id).parent
        facts = json.loads((sets[name] / "lods.json").read_text())
        expected = [lv for lv in facts["levels"] if lv["level"] > 0]
        assert len(expected) == 2
        # the same LOD files, byte for byte, and for Source the same QC fragment
        for lv in expected:
            assert (out / folder / lv["file"]).read_bytes() == (sets[name] / lv["file"]).read_bytes(), lv[
                "file"
            ]
        written = sorted(p.name for p in (out / folder).iterdir() if p.suffix.lower() in (".smd", ".qc"))
        lod_files = sorted(p.name for p in sets[name].iterdir() if p.suffix.lower() in (".smd", ".qc"))
        assert written == lod_files
        if qc is None:
            assert not list((out / folder).glob("*.qc"))
        else:
            text = (out / folder / qc).read_text()
            assert text == (sets[name] / qc).read_text() and text.count("$lod ") == 2
        # the manifest has each LOD's figures as lods.json has them (switch points too)
        record = records[model_id]
        assert record["measured"] == facts["measured"] == "posed"
        keys = ("level", "triangles", "vertices", "hausdorff", "hausdorff_rel", "rms", "rms_rel",
                "source_threshold", "screen_fraction")  # fmt: skip
        assert [{k: lv[k] for k in keys} for lv in record["levels"]] == [
            {k: lv[k] for k in keys} for lv in expected
        ]
        if qc is not None:
            assert [o["path"] for o in record["outputs"] if o["format"] == "qc"] == [f"{folder}/{qc}"]
    assert "$lod " in lod_run["run"].stdout  # -v: each model's line gives its thresholds


def test_the_report_shows_each_lods_thresholds(lod_run: dict) -> None:
    parser = _Cells()
    parser.feed(lod_run["page"].read_text())
    records = {
        json.loads(line)["model"]: json.loads(line)
        for line in (lod_run["out"] / b.MANIFEST).read_text().splitlines()
    }
    assert sorted(parser.models) == sorted(records)
    for model_id, rows in parser.models.items():
        head, lod0, *levels = rows
        assert head[:8] == [
            "LOD",
            "triangles",
            "kept",
            "vertices",
            "Hausdorff (posed)",
            "RMS",
            "$lod",
            "screen",
        ]
        assert lod0[0] == "LOD0"
        figures = records[model_id]["levels"]
        assert len(levels) == len(figures) == 2
        for row, lv in zip(levels, figures, strict=True):
            assert row[0] == f"LOD{lv['level']}" and row[1] == f"{lv['triangles']:,}"
            assert row[4].startswith(f"{100 * lv['hausdorff_rel']:.3g}%")
            assert row[6] == f"{lv['source_threshold']:.4g}" and float(row[6]) > 0
            assert row[7] == f"{100 * lv['screen_fraction']:.3g}%"
    # and a browser shows every model's section with its thresholds (where Chromium is installed)
    look = _chromium_look(lod_run["page"])
    if look is not None:
        shown = {m["id"]: m for m in look()["models"]}
        assert sorted(shown) == sorted(records) and all(m["shown"] for m in shown.values())
        for model_id, m in shown.items():
            for lv in records[model_id]["levels"]:
                assert f"{lv['source_threshold']:.4g}" in m["text"], (model_id, m["text"])


def test_changed_lod_options_rerun_and_unchanged_skip(lod_run: dict, tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    _copy_tree(lod_run["src"], src, folder_times=True)
    _copy_tree(lod_run["out"], out)
    # the clone's inputs have new stats: hashed again, found unchanged (no work)
    r = _cli(str(src), "-o", str(out), *LOD_ARGS, "-v", env=_env())
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("unchanged ") == 2 and "made " not in r.stdout, r.stdout
    plan = b.plan_batch([src], out, b.Settings(lod=b.LodOptions(levels=2, frames=4, pixels=2.0)))
    assert {(j.action, j.reason) for j in b.decide(plan, b.Manifest(out))} == {("make", "settings changed")}
    # one level fewer: made again, the second level's files and the QC's second $lod are gone
    r = _cli(str(src), "-o", str(out), "--levels", "1", "--frames", "4", "-v", env=_env())
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("made ") == 2 and "(settings changed)" in r.stdout, r.stdout
    goblin = out / "source-goblin"
    assert (goblin / "Goblin_Reference_lod1.smd").is_file() and not (
        goblin / "Goblin_Reference_lod2.smd"
    ).exists()
    assert (goblin / "Goblin_Reference_lod.qc").read_text().count("$lod ") == 1
    assert not (out / "goldsrc-dwarf" / "ref_lod2.smd").exists()


def test_an_earlier_batchs_output_below_a_source_is_not_made_again(tmp_path: Path) -> None:
    """A batch whose OUT lies inside its source folder, then another into a second OUT: the first OUT's
    LODs are no models of the second (they were: LODs of LODs), and the plan says why it left them."""
    from meshreducer import sample

    src = tmp_path / "project"
    sample.write(src / "creature")
    first = b.run_batch(b.plan_batch([src], src / "lods", _settings()), jobs=1)
    assert first.count("made") == 1
    plan = b.plan_batch([src], src / "lods-again", _settings())
    assert [m.id for m in plan.models] == ["creature/creature.smd"]
    assert any(str(src / "lods") in note and "earlier batch" in note for note in plan.notes)


@pytest.mark.parametrize("where", ["beside", "below"])
def test_a_lod_set_below_a_source_is_not_made_again(tmp_path: Path, where: str) -> None:
    """The files of a set `meshreducer lod` wrote below a source (into a folder of its own, or beside
    the reference) are no models of a batch (they were: LODs of LODs); the reference beside them
    is, and the plan says what it left out."""
    from click.testing import CliRunner

    from meshreducer import sample
    from meshreducer.cli import main

    src = tmp_path / "project"
    paths = sample.write(src / "creature")
    folder = src / "creature" / ("lods" if where == "below" else "")
    args = ["lod", str(paths["reference"]), "--anim", str(paths["animation"]), "-o", str(folder), "-q"]
    if where == "beside":
        args += ["--format", "obj"]  # LOD0 copied too, each level with its .mtl
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    plan = b.plan_batch([src], tmp_path / "out", _settings())
    assert [m.id for m in plan.models] == ["creature/creature.smd"]
    assert any(str(folder).rstrip("/") in note and "LOD set" in note for note in plan.notes), plan.notes


# ------------------------------------------------------------------------------------------ formats


def test_glb_outputs(source: Path, tmp_path: Path) -> None:
    if not b.gltf_available():
        pytest.skip("this installation has no glTF writer yet (meshreducer.io.gltf)")
    from meshreducer.io import load

    out = tmp_path / "out"
    plan = b.plan_batch([source / "source-goblin"], out, _settings(formats=("glb", "smd")))
    result = b.run_batch(plan, jobs=1)
    assert result.count("made") == 1, [o.reason for o in result.failed]
    lod = load(out / "Goblin_Reference_lod1.glb")
    assert lod.mesh.triangle_count == result.outcomes[0].record["levels"][0]["triangles"]
    assert [a.name for a in lod.animations] == ["Goblin_Anim"]


@pytest.mark.parametrize("lod_set", [False, True], ids=["reductions", "lod-set"])
def test_glb_inputs_keep_their_own_animations(tmp_path: Path, lod_set: bool) -> None:
    """A glTF that carries its own animation (as Blender writes characters): plain reductions and a
    LOD set measured in its poses are made, and every LOD keeps the animation. (The batch once
    failed on such a file with an internal error: it matched the model's animations against the
    attached files' only.)"""
    if not b.gltf_available():
        pytest.skip("this installation has no glTF writer yet (meshreducer.io.gltf)")
    from meshreducer import sample
    from meshreducer.io import load, save

    src, out = tmp_path / "src", tmp_path / "out"
    src.mkdir()
    model = sample.load()
    save(model, src / "lizard.glb")
    settings = b.Settings(formats=("glb",)) if lod_set else _settings(formats=("glb",))
    result = b.run_batch(b.plan_batch([src], out, settings), jobs=1)
    assert result.count("made") == 1, [o.reason for o in result.failed]
    record = result.outcomes[0].record
    assert record["animations"] == [sample.ANIMATION]
    levels = record["levels"]
    assert len(levels) == (3 if lod_set else 2)
    for level, figures in enumerate(levels, start=1):
        lod = load(out / f"lizard_lod{level}.glb")
        assert lod.mesh.triangle_count == figures["triangles"] < model.mesh.triangle_count
        assert [a.name for a in lod.animations] == [sample.ANIMATION]
        assert lod.animations[0].frame_count == model.animations[0].frame_count


def test_the_manifest_the_line_and_the_report_say_where_uv_seams_moved(corpus: Path, tmp_path: Path) -> None:
    """As `reduce` and `lod` say it: the dwarf at 10% is made with its seams free (they stop the
    reduction at 250 triangles), at 50% they hold. A GoldSrc model's line names no $lod (it has none)."""
    src, out, page = tmp_path / "src", tmp_path / "out", tmp_path / "report.html"
    _copy_tree(corpus / "goldsrc-dwarf", src / "goldsrc-dwarf")
    r = _cli(str(src), "-o", str(out), "--ratio", "0.5,0.1", "-v", "--report", str(page), env=_env())
    assert r.returncode == 0, r.stderr
    (record,) = [json.loads(line) for line in (out / b.MANIFEST).read_text().splitlines()]
    first, second = record["levels"]
    assert (first["seams_free_from_start"], first["seams_relaxed_at"], first["relaxed"]) == (False, None, [])
    assert second["seams_free_from_start"] and second["seams_relaxed_at"] > second["triangles"]
    said = (
        f"LOD2: uv seams free from the start (held, they stop the reduction at {second['seams_relaxed_at']:,}"
    )
    assert f"  {said}" in r.stdout.splitlines()[-2] and "LOD1: uv" not in r.stdout
    assert "$lod" not in r.stdout and "1 model: 1 made" in r.stdout
    text = page.read_text()
    assert said in text and "LOD1: uv" not in text


@pytest.mark.parametrize("lod_set", [False, True], ids=["reductions", "lod-set"])
def test_a_glbs_animation_goes_beside_its_smd_lods(tmp_path: Path, lod_set: bool) -> None:
    """SMD LODs of a glTF that holds an animation get it as an animation SMD beside them (an SMD
    reference holds none: the batch once wrote LODs with nothing to play). A second run finds the
    model unchanged; a run to glb only removes the file."""
    if not b.gltf_available():
        pytest.skip("this installation has no glTF writer yet (meshreducer.io.gltf)")
    from meshreducer import sample
    from meshreducer.io import load, save

    src, out = tmp_path / "src", tmp_path / "out"
    src.mkdir()
    save(sample.load(), src / "lizard.glb")
    settings = b.Settings(formats=("smd",)) if lod_set else _settings(formats=("smd",))
    page = tmp_path / "report.html"
    result = b.run_batch(b.plan_batch([src], out, settings), jobs=1, report=page)
    assert result.count("made") == 1, [o.reason for o in result.failed]
    walk = out / f"lizard_{sample.ANIMATION}.smd"
    record = result.outcomes[0].record
    assert [o["path"] for o in record["outputs"] if o["format"] == "smd-animation"] == [walk.name]
    # the report names it as what it is (it once called every file beside the levels a QC fragment)
    text = page.read_text()
    assert f'animation: <span class="files">{walk.name}</span>' in text
    assert ('QC fragment: <span class="files">lizard_lod.qc</span>' in text) is lod_set
    lod = load(out / "lizard_lod1.smd", animations=[walk])
    assert lod.animations[0].frame_count == 41 and len(lod.skeleton) == len(sample.load().skeleton)
    if lod_set:  # the QC plays it at the glb's rate
        fps = sample.load().animations[0].fps
        assert (
            f'$sequence "{sample.ANIMATION}" "{walk.name}" fps "{fps:g}"'
            in (out / "lizard_lod.qc").read_text()
        )
    again = b.run_batch(b.plan_batch([src], out, settings), jobs=1)
    assert [(o.status, o.reason) for o in again.outcomes] == [("skipped", "unchanged")]
    settings = b.Settings(formats=("glb",)) if lod_set else _settings(formats=("glb",))
    b.run_batch(b.plan_batch([src], out, settings), jobs=1)
    assert not walk.exists() and (out / "lizard_lod1.glb").is_file()


# -------------------------------------------------------------------------------------------- report

PLAYWRIGHT = ROOT / "tests" / "clients" / "node_modules" / "playwright-core"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"

_LOOK = """
import { createRequire } from 'module';
const require = createRequire(import.meta.url);
const { chromium } = require(process.argv[2]);
const browser = await chromium.launch({ executablePath: process.argv[3], args: ['--no-sandbox'] });
try {
  const page = await browser.newPage();
  await page.goto('file://' + process.argv[4]);
  const models = await page.evaluate(() => Array.from(document.querySelectorAll('section.model')).map(s => {
    const r = s.getBoundingClientRect();
    return { id: s.dataset.model, shown: r.width > 0 && r.height > 0 && getComputedStyle(s).visibility !== 'hidden',
             text: s.innerText, images: Array.from(s.querySelectorAll('img')).map(i => i.complete ? i.naturalWidth : 0) };
  }));
  const failures = await page.evaluate(() => Array.from(document.querySelectorAll('.failures li')).map(li => li.innerText));
  console.log(JSON.stringify({ models, failures }));
} finally {
  await browser.close();
}
"""


def _chromium_look(page: Path):
    """A function that opens `page` in headless Chromium and returns its model sections and failures
    as shown; None when node, Debian's chromium or playwright-core is missing."""
    node = shutil.which("node")
    if node is None or not PLAYWRIGHT.is_dir() or not Path(CHROMIUM).is_file():
        return None
    script = page.parent / "look.mjs"
    script.write_text(_LOOK)

    def look() -> dict:
        seen = subprocess.run(
            [node, str(script), str(PLAYWRIGHT), CHROMIUM, str(page)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert seen.returncode == 0, seen.stderr
        return json.loads(seen.stdout)

    return look


def test_report_shows_every_model_in_chromium(broken: dict, gl_context) -> None:
    page, bad = broken["page"], broken["bad"]
    look = _chromium_look(page)
    if look is None:
        pytest.skip("needs node, Debian's chromium and playwright-core (npm ci --prefix tests/clients)")
    shown = look()
    models = {m["id"]: m for m in shown["models"]}
    assert sorted(models) == [
        "broken/bad.smd",
        "creature/creature.smd",
        "goldsrc-dwarf/ref.SMD",
        "obj-cottage/cottage.obj",
        "source-goblin/Goblin_Reference.smd",
    ]
    assert all(m["shown"] for m in models.values())
    for model_id, m in models.items():
        if model_id == "broken/bad.smd":
            assert m["images"] == [] and "oops" in m["text"]
            continue
        # one strip of LOD0..2, drawn (an image that failed to decode has no width)
        assert m["images"] == [3 * b.THUMB_SIZE[0]], (model_id, m["images"])
        assert "LOD2" in m["text"] and "50% of the triangles" in m["text"]
    assert len(shown["failures"]) == 1 and str(bad) in shown["failures"][0]
    text = page.read_text()
    sources = re.findall(r'(?:src|href)="([^"#][^"]*)"', text)
    assert sources and all(s.startswith("data:image/png;base64,") for s in sources)  # self-contained

    # a second run makes nothing new (but tries the broken model again) and still shows every picture
    page.unlink()
    r = _cli(
        str(broken["source"]), "-o", str(broken["out"]), "--ratio", LEVELS, "-k", "--report", str(page), "-v"
    )
    assert r.stdout.count("unchanged ") == 4, r.stdout
    again = look()
    assert sorted(m["id"] for m in again["models"]) == sorted(models)
    assert sum(m["images"] == [3 * b.THUMB_SIZE[0]] for m in again["models"]) == 4
