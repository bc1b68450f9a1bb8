"""Real glTF clients on the files our writer makes: the Khronos glTF-Validator, three.js under node (an
independent skinning evaluator), three.js in headless chromium (rendered beside our renderer),
Blender's own importer, and gltfpack.

The clients come from tests/clients (node packages pinned in package.json, installed by
``npm ci --prefix tests/clients``; Debian's chromium and blender). Without them the tests skip, saying
what is missing, except on CI (CI=true), which installs them all: there a missing client is a failure.
One module-scoped fixture writes every file once; each client runs once over all of them.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import meshreducer
from meshreducer import anim, axes, sample
from meshreducer.io import gltf_write
from meshreducer.model import Model

pytestmark = pytest.mark.corpus

ROOT = Path(__file__).resolve().parents[1]
CLIENTS = ROOT / "tests" / "clients"
NODE_MODULES = CLIENTS / "node_modules"
CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")
TIMEOUT = 600  # seconds for one client's run over every file
TOLERANCE = 1e-5  # of the bounding-box diagonal
FRACTIONS = (0.0, 0.25, 0.5, 0.9)  # of an animation's duration
ROUND_TRIP_TIMES = (0.0, 4.0, 8.0, 12.0)


def _on_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def _missing(reason: str) -> None:
    if _on_ci():
        pytest.fail(f"CI lacks a glTF client: {reason}")
    pytest.skip(reason)


def _node() -> str:
    node = shutil.which("node")
    if node is None:
        _missing("node is not installed (Debian: nodejs)")
    for package in ("gltf-validator", "three", "playwright-core", "gltfpack"):
        if not (NODE_MODULES / package / "package.json").is_file():
            _missing(f"node package {package} is absent: run npm ci --prefix tests/clients")
    return node


def _run(command: list[str], what: str) -> str:
    result = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT, cwd=CLIENTS)
    if result.returncode != 0:
        raise AssertionError(f"{what} failed ({result.returncode}):\n{result.stderr[-4000:]}")
    return result.stdout


# ------------------------------------------------------------------------------------ the files


@dataclass
class Written:
    """A file the writer made, the model it was written from as glTF holds it (Y-up), and where to
    pose it."""

    path: Path
    model: Model
    animation: str | None = None
    times: list[float] = field(default_factory=list)
    textured_primitives: int = 0

    def corners(self) -> list[np.ndarray]:
        """The model's triangle corners of each written primitive (one per material with triangles,
        in material order, triangles in the model's order)."""
        mesh = self.model.mesh
        if not self.model.materials:
            return [mesh.triangles.ravel()]
        return [
            mesh.triangles[mesh.material_ids == m].ravel()
            for m in range(len(self.model.materials))
            if np.any(mesh.material_ids == m)
        ]

    def posed(self) -> np.ndarray:
        """Our positions (T, N, 3) at `times` (the reference pose of a static model)."""
        if self.animation is None:
            return self.model.mesh.positions[None]
        return anim.bake_model(self.model, self.animation, times=self.times)


NAMES = [
    "goblin",
    "dwarf",
    "creature",
    "cottage",
    "goblin_lod50",
    "goblin_gltf",
    "goblin_round_trip",
    "synthetic",
]
# test_gltf_write's two-root model with jumps (STEP tracks, a key one float32 step later), scales and
# a bone listed twice; posed around its jump at 0.5 s, not on it (where the moved key still holds).
SYNTHETIC_TIMES = [0.0, 0.25, 0.49, 0.51, 0.9]


def _synthetic(folder: Path) -> Model:
    from test_gltf_write import skinned_model

    model = skinned_model(folder)
    model.mesh.bone_weights[0] = [0.5, 0.2, 0.2, 0.1, 0.0, 0.0]  # 4 links: glTF keeps them all
    return model


def _reader():
    try:
        from meshreducer.io import gltf
    except ImportError:
        return None
    return getattr(gltf, "read", None)


@pytest.fixture(scope="module")
def files(corpus, tmp_path_factory) -> dict[str, Written]:
    out = tmp_path_factory.mktemp("gltf_clients")
    goblin = meshreducer.load(
        corpus / "source-goblin" / "Goblin_Reference.smd",
        animations=[corpus / "source-goblin" / "Goblin_Anim.smd"],
    )
    dwarf = meshreducer.load(
        corpus / "goldsrc-dwarf" / "ref.SMD", animations=[corpus / "goldsrc-dwarf" / "run.SMD"]
    )
    models = {
        "goblin": (goblin, "goblin.glb"),
        "dwarf": (dwarf, "dwarf.glb"),
        "creature": (sample.load(), "creature.glb"),
        "cottage": (meshreducer.load(corpus / "obj-cottage" / "cottage.obj"), "cottage.glb"),
        "goblin_lod50": (meshreducer.simplify(goblin, ratio=0.5), "goblin_lod50.glb"),
        "goblin_gltf": (goblin, "separate/goblin.gltf"),
        "synthetic": (_synthetic(out), "synthetic.glb"),
    }
    read = _reader()
    if read is not None:
        models["goblin_round_trip"] = (read(corpus / "gltf-goblin-blender" / "goblin.glb"), "round_trip.glb")
    written = {}
    for name, (model, file) in models.items():
        path = out / file
        path.parent.mkdir(exist_ok=True)
        gltf_write.write(model, path)
        turned = axes.reoriented(model, "y")
        animation = turned.animations[0] if turned.animations else None
        times = [0.0] if animation is None else [f * animation.duration for f in FRACTIONS]
        if name == "goblin_round_trip":
            times = list(ROUND_TRIP_TIMES)
        if name == "synthetic":
            times = list(SYNTHETIC_TIMES)
        textured = sum(
            1
            for m, material in enumerate(turned.materials)
            if np.any(turned.mesh.material_ids == m)
            and (material.texture is not None or material.image is not None)
        )
        written[name] = Written(path, turned, None if animation is None else animation.name, times, textured)
    return written


def _file(files: dict[str, Written], name: str) -> Written:
    if name not in files:
        pytest.skip("the glTF reader (io/gltf.py) has not landed: no round trip to write")
    return files[name]


# --------------------------------------------------------------------------------- the validator


@pytest.fixture(scope="module")
def validator(files, corpus) -> dict[str, dict]:
    node = _node()
    paths = [str(w.path) for w in files.values()] + [str(corpus / "gltf-goblin-blender" / "goblin.glb")]
    return json.loads(_run([node, "validate.mjs", *paths], "glTF-Validator"))


def _issues(report: dict) -> str:
    return json.dumps(report["issues"], indent=1)


def test_validator_sees_the_warning_of_blenders_goblin(validator, corpus):
    """The harness sees warnings: Blender's goblin.glb has exactly one (its skinned mesh is a child)."""
    report = validator[str(corpus / "gltf-goblin-blender" / "goblin.glb")]
    issues = report["issues"]
    assert issues["numErrors"] == 0, _issues(report)
    assert issues["numWarnings"] == 1, _issues(report)
    warnings = [m["code"] for m in issues["messages"] if m["severity"] == 1]
    assert warnings == ["NODE_SKINNED_MESH_NON_ROOT"], _issues(report)


@pytest.mark.parametrize("name", NAMES)
def test_validator_finds_no_error_and_no_warning(validator, files, name):
    written = _file(files, name)
    report = validator[str(written.path)]
    assert report["issues"]["numErrors"] == 0, _issues(report)
    assert report["issues"]["numWarnings"] == 0, _issues(report)
    assert report["info"]["animationCount"] == len(written.model.animations)
    if written.path.suffix == ".gltf":  # its .bin and image were read from beside it
        storages = {r["pointer"]: r["storage"] for r in report["info"]["resources"]}
        assert storages["/buffers/0"] == "external" and storages["/images/0"] == "external"


# -------------------------------------------------------------------------- three.js under node


@pytest.fixture(scope="module")
def three(files, corpus, tmp_path_factory) -> dict[str, dict]:
    node = _node()
    folder = tmp_path_factory.mktemp("three")
    jobs = [{"file": str(w.path), "animation": w.animation, "times": w.times} for w in files.values()]
    if "goblin_round_trip" in files:
        source = corpus / "gltf-goblin-blender" / "goblin.glb"
        jobs.append({"file": str(source), "animation": 0, "times": list(ROUND_TRIP_TIMES)})
    (folder / "jobs.json").write_text(json.dumps(jobs))
    _run([node, "three_pose.mjs", str(folder / "jobs.json"), str(folder / "out.json")], "three.js")
    return {r["file"]: r for r in json.loads((folder / "out.json").read_text())}


def _three_corners(result: dict, time_index: int) -> list[np.ndarray]:
    """three.js's posed positions of each primitive's corners at one time."""
    out = []
    for mesh in result["meshes"]:
        positions = np.asarray(mesh["positions"][time_index]).reshape(-1, 3)
        out.append(positions[np.asarray(mesh["index"])])
    return out


def _worst(written: Written, result: dict, ours: np.ndarray, pairs) -> float:
    """The largest distance between three.js's corners at time index i and ours at time index j, over
    `pairs` (i, j), relative to the model's diagonal."""
    diagonal = written.model.mesh.diagonal()
    worst = 0.0
    corners = written.corners()
    for i, j in pairs:
        theirs = _three_corners(result, i)
        assert [len(c) for c in theirs] == [len(c) for c in corners]
        for c_theirs, c_ours in zip(theirs, corners, strict=True):
            worst = max(worst, float(np.abs(c_theirs - ours[j][c_ours]).max()) / diagonal)
    return worst


@pytest.mark.parametrize("name", NAMES)
def test_three_poses_equal_ours(three, files, name):
    written = _file(files, name)
    result = three[str(written.path)]
    skinned = written.model.skeleton is not None
    assert all(m["skinned"] == skinned for m in result["meshes"])
    if skinned:
        assert {m["joints"] for m in result["meshes"]} == {len(written.model.skeleton)}
        (clip,) = result["clips"]
        assert clip["name"] == written.animation
        assert abs(clip["duration"] - written.model.animations[0].duration) < 1e-5
    ours = written.posed()
    pairs = [(i, i) for i in range(len(ours))]
    worst = _worst(written, result, ours, pairs)
    assert worst <= TOLERANCE, f"three.js and ours differ by {worst:.3g} of the diagonal"


def test_three_harness_sees_a_wrong_time(three, files):
    """The comparison can fail: three.js at half the walk against ours at a quarter."""
    written = files["goblin"]
    worst = _worst(written, three[str(written.path)], written.posed(), [(2, 1)])
    assert worst > 1e-2


def test_three_round_trip_poses_as_blenders_goblin(three, files, corpus):
    """corpus goblin.glb -> our reader -> our writer: posed by three.js as the input is."""
    written = _file(files, "goblin_round_trip")
    source = three[str(corpus / "gltf-goblin-blender" / "goblin.glb")]
    ours = three[str(written.path)]
    diagonal = written.model.mesh.diagonal()
    for i in range(len(ROUND_TRIP_TIMES)):
        a = np.concatenate(_three_corners(source, i))
        b = np.concatenate(_three_corners(ours, i))
        assert a.shape == b.shape
        worst = float(np.abs(a - b).max()) / diagonal
        assert worst <= TOLERANCE, f"t = {ROUND_TRIP_TIMES[i]} s: {worst:.3g} of the diagonal"


def test_three_reads_every_image(three, files):
    jpeg, png = [0xFF, 0xD8, 0xFF], [0x89, 0x50, 0x4E, 0x47, 0x0D, 0x0A, 0x1A, 0x0A]
    (goblin,) = three[str(files["goblin"].path)]["images"]
    assert goblin["mimeType"] == "image/jpeg" and goblin["head"][:3] == jpeg
    dwarf = three[str(files["dwarf"].path)]["images"]
    assert [(i["mimeType"], i["head"]) for i in dwarf] == [("image/png", png)] * 2  # BMPs converted
    (separate,) = three[str(files["goblin_gltf"].path)]["images"]
    assert separate["uri"] == "goblin.jpg"
    assert separate["length"] == (files["goblin_gltf"].path.parent / "goblin.jpg").stat().st_size
    assert three[str(files["cottage"].path)]["images"] == []  # its textures are missing from the corpus


# --------------------------------------------------------------------------- three.js in chromium

BROWSER_JOBS = {  # name: fraction of the duration
    "goblin": 0.5,
    "dwarf": 0.25,
    "creature": 0.5,
    "cottage": 0.0,
    "goblin_lod50": 0.9,
    "goblin_gltf": 0.25,
}
SIZE = (800, 600)  # render_image's default
# A background no model's texture has near it, so that dark texels (the dwarf's iron) stay inside the
# silhouette, however the two renderers light them.
MAGENTA = (1.0, 0.0, 1.0)


@pytest.fixture(scope="module")
def browser(files, gl_context, tmp_path_factory) -> dict[str, tuple[np.ndarray, np.ndarray, dict]]:
    from meshreducer.render.camera import Camera
    from meshreducer.render.headless import pose_matrices, posed_bbox, render_image

    node = _node()
    if not Path(CHROMIUM).exists():
        _missing(f"no chromium at {CHROMIUM} (Debian: chromium)")
    folder = tmp_path_factory.mktemp("browser")
    width, height = SIZE
    jobs, ours = [], {}
    for name, fraction in BROWSER_JOBS.items():
        written = files[name]
        model = written.model
        time = None if written.animation is None else fraction * model.animations[0].duration
        bones = pose_matrices(model, written.animation, None, time)
        camera = Camera.frame(*posed_bbox(model, bones), up_axis="y")
        image = render_image(
            model, size=SIZE, bone_matrices=bones, camera=camera, ctx=gl_context, background=MAGENTA
        )
        image.save(folder / f"{name}_ours.png")
        ours[name] = np.asarray(image)
        jobs.append(
            {
                "file": str(written.path),
                "animation": written.animation,
                "time": time or 0.0,
                "view": camera.view_matrix().astype(np.float64).T.ravel().tolist(),
                "projection": camera.projection_matrix(width / height).astype(np.float64).T.ravel().tolist(),
                "width": width,
                "height": height,
                "background": list(MAGENTA),
                "out": str(folder / f"{name}_three.png"),
            }
        )
    (folder / "jobs.json").write_text(json.dumps(jobs))
    results = json.loads(_run([node, "three_render.mjs", str(folder / "jobs.json")], "chromium + three.js"))
    return {
        name: (ours[name], np.asarray(Image.open(r["out"]).convert("RGB")), r)
        for name, r in zip(BROWSER_JOBS, results, strict=True)
    }


def _silhouette(image: np.ndarray) -> np.ndarray:
    """Pixels that differ from the background (the corner pixel: models are framed with a margin)."""
    return np.abs(image.astype(np.int16) - image[0, 0].astype(np.int16)).max(axis=-1) > 8


def iou(a: np.ndarray, b: np.ndarray) -> float:
    sa, sb = _silhouette(a), _silhouette(b)
    return float((sa & sb).sum()) / max(float((sa | sb).sum()), 1.0)


@pytest.mark.gl
@pytest.mark.parametrize("name", list(BROWSER_JOBS))
def test_chromium_draws_our_silhouette(browser, files, name):
    ours, theirs, result = browser[name]
    assert theirs.shape == ours.shape
    errors = [m for m in result["console"] if m.startswith(("error", "pageerror"))]
    assert not errors, errors
    assert result["textures"] == files[name].textured_primitives  # the images decoded in the browser
    covered = _silhouette(theirs).mean()
    assert 0.01 < covered < 0.9, f"the model covers {covered:.1%} of the picture"
    value = iou(ours, theirs)
    # 0.9 is the issue's bar; the two renderers agree to about 0.999 here (edges differ by a pixel)
    assert value >= 0.98, f"silhouette IoU {value:.4f} ({result['out']})"


@pytest.mark.gl
def test_silhouettes_of_different_poses_differ(browser):
    """The IoU can fail: our goblin at half its walk against chromium's at a quarter."""
    assert iou(browser["goblin"][0], browser["goblin_gltf"][1]) < 0.9


# ------------------------------------------------------------------------------------- Blender


@pytest.fixture(scope="module")
def blender(files, corpus, tmp_path_factory) -> dict[str, dict]:
    executable = shutil.which("blender")
    if executable is None:
        _missing("blender is not installed (Debian: blender, python3-numpy)")
    out = tmp_path_factory.mktemp("blender") / "out.json"
    paths = [str(w.path) for w in files.values()] + [str(corpus / "gltf-goblin-blender" / "goblin.glb")]
    command = [executable, "-b", "--factory-startup", "--python", str(CLIENTS / "blender_import.py"), "--"]
    _run([*command, str(out), *paths], "Blender")
    return json.loads(out.read_text())


def _gltf_json(path: Path) -> dict:
    data = path.read_bytes()
    if path.suffix.lower() == ".gltf":
        return json.loads(data)
    (length,) = struct.unpack_from("<I", data, 12)  # the first chunk of a GLB is its JSON
    return json.loads(data[20 : 20 + length])


def _gltf_vertices(path: Path) -> int:
    """The number of glTF vertices (POSITION elements over the primitives) of a file."""
    doc = _gltf_json(path)
    primitives = [p for m in doc.get("meshes", []) for p in m["primitives"]]
    return sum(doc["accessors"][p["attributes"]["POSITION"]]["count"] for p in primitives)


def test_blender_keeps_the_gltf_vertices_of_blenders_goblin(blender, corpus):
    """What Blender's importer counts: one vertex per glTF vertex (it neither merges nor splits), so
    our files' counts compare with their own glTF vertex counts."""
    path = corpus / "gltf-goblin-blender" / "goblin.glb"
    (mesh,) = blender[str(path)]["meshes"]
    assert mesh["vertices"] == _gltf_vertices(path) == 1679


@pytest.mark.parametrize("name", NAMES)
def test_blender_imports_our_file(blender, files, name):
    written = _file(files, name)
    summary = blender[str(written.path)]
    assert "error" not in summary, summary.get("error")
    model = written.model
    assert sum(m["vertices"] for m in summary["meshes"]) == _gltf_vertices(written.path)
    # and that is every vertex of the model's triangles, once per material that uses it
    assert _gltf_vertices(written.path) == sum(len(np.unique(c)) for c in written.corners())
    assert sum(m["faces"] for m in summary["meshes"]) == model.mesh.triangle_count
    if model.skeleton is None:
        assert summary["armatures"] == [] and summary["actions"] == []
        return
    (armature,) = summary["armatures"]
    assert armature["bones"] == len(model.skeleton)
    (action,) = summary["actions"]
    assert action["frame_range"] == pytest.approx(
        [0.0, model.animations[0].duration * summary["fps"]], abs=1e-3
    )


# ------------------------------------------------------------------------------------- gltfpack


def test_gltfpack_reads_every_file(files, tmp_path):
    node = _node()
    cli = str(NODE_MODULES / "gltfpack" / "cli.js")
    for written in files.values():
        result = subprocess.run(
            [node, cli, "-i", str(written.path), "-o", str(tmp_path / "packed.glb"), "-noq", "-v"],
            capture_output=True,
            text=True,
            timeout=TIMEOUT,
        )
        assert result.returncode == 0, result.stderr
        assert "Warning" not in result.stdout + result.stderr, result.stdout + result.stderr
        assert (tmp_path / "packed.glb").stat().st_size > 0


@pytest.mark.parametrize("name", ["goblin", "dwarf", "creature"])
def test_gltfpacks_quantized_skins_read_at_their_real_size(files, name, tmp_path):
    """gltfpack's default output stores positions as 14-bit integers and folds their dequantization
    into the inverse bind matrices. Read back, it lies on the file it was packed from, at rest and
    posed (the reader once took the integers as the bind pose: a model 1,000 times too large)."""
    from meshreducer.metrics import posed_distance, surface_distance

    node = _node()
    written = files[name]
    packed = tmp_path / "quantized.glb"
    _run(
        [node, str(NODE_MODULES / "gltfpack" / "cli.js"), "-i", str(written.path), "-o", str(packed)],
        "gltfpack",
    )
    model = meshreducer.load(packed)
    assert "KHR_mesh_quantization" in _gltf_json(packed).get("extensionsRequired", [])
    original = meshreducer.load(written.path)
    assert surface_distance(original.mesh, model.mesh)["hausdorff_rel"] < 2e-4  # 14 bits: 3-5e-5 here
    assert posed_distance(original, model, frames=8)["hausdorff_rel"] < 5e-4  # and 12-bit rotations
