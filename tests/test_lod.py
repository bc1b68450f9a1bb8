"""LOD sets: the chain and its switch points (lod.py) and `meshreducer lod` as a modder runs it."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from click.testing import CliRunner

import meshreducer
from meshreducer.cli import main
from meshreducer.errors import SimplifyError
from meshreducer.lod import MIN_SHRINK, lod_chain, qc_fragment, switch_points
from test_pose_aware import bending_cylinder


def run(*args) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


def test_switch_points_follow_the_pixel_rule():
    # an error of 0.5 units at 1 pixel: Source's threshold 100 x 0.5 / 1; a 10-unit model at 1080 px
    threshold, fraction = switch_points(0.5, 10.0, 1.0)
    assert threshold == pytest.approx(50.0)
    assert fraction == pytest.approx(10.0 / (1080 * 0.5))
    assert switch_points(0.5, 10.0, 2.0)[0] == pytest.approx(25.0)  # two pixels allowed: switch sooner
    assert switch_points(0.0, 10.0, 1.0) == (0.0, 1.0)
    with pytest.raises(SimplifyError):
        switch_points(0.5, 10.0, 0.0)


def test_chain_levels_shrink_and_thresholds_rise():
    model = bending_cylinder()
    chain = lod_chain(model, levels=3, samples=5_000, frames=2)
    assert [lod.level for lod in chain] == [0, 1, 2, 3]
    counts = [lod.triangles for lod in chain]
    assert all(a / b >= MIN_SHRINK for a, b in itertools.pairwise(counts))
    thresholds = [lod.threshold for lod in chain]
    assert thresholds == sorted(thresholds) and thresholds[1] > 0
    assert all(0 < lod.screen_fraction <= 1 for lod in chain)
    # errors are measured in the poses: the bent frame is one of the frames measured
    assert chain[-1].hausdorff > 0 and chain[-1].rms <= chain[-1].hausdorff


def test_max_error_ends_the_chain():
    model = bending_cylinder()
    full = lod_chain(model, ratios=[0.5, 0.25, 0.1, 0.05], samples=5_000, frames=2)
    limit = (full[2].hausdorff_rel + full[3].hausdorff_rel) / 2
    limited = lod_chain(model, ratios=[0.5, 0.25, 0.1, 0.05], max_error=limit, samples=5_000, frames=2)
    assert len(limited) == 3
    assert all(lod.hausdorff_rel <= limit for lod in limited)


def test_chain_stops_where_a_level_adds_little():
    model = bending_cylinder()
    chain = lod_chain(model, ratios=[0.5, 0.4], samples=2_000, frames=2)
    assert [lod.level for lod in chain] == [0, 1]  # 0.4 of LOD0 is only 1.25x smaller than 0.5
    with pytest.raises(SimplifyError, match="ratios must fall"):
        lod_chain(model, ratios=[0.25, 0.5])


def test_qc_fragment_quotes_numbers_and_names():
    text = qc_fragment("ref.smd", [(12.5, "ref_lod1.smd"), (40.0, "ref_lod2.smd")], shadow="ref_lod2.smd")
    assert text.splitlines()[:4] == ['$lod "12.5"', "{", '    replacemodel "ref.smd" "ref_lod1.smd"', "}"]
    assert "$shadowlod" in text


def _qc_blocks(path):
    """($lod threshold or None for $shadowlod, reference, replacement) read back with srctools' tokenizer."""
    tokenizer = pytest.importorskip("srctools.tokenizer")
    blocks, words = [], []
    with open(path, encoding="utf-8") as f:
        for token, value in tokenizer.Tokenizer(f.read(), string_bracket=False):
            if token is tokenizer.Token.STRING:
                words.append(value)
            elif token is tokenizer.Token.BRACE_CLOSE:
                blocks.append(list(words))
                words.clear()
    return blocks


def _every_vertex_matches_the_reference(lod_model, reference):
    """studiomdl's rule (UnifyLODs.cpp, Source SDK): a LOD vertex takes its weights from the LOD0
    vertex of its material within 0.01 units, uv 0.01 and normal 10 degrees; else, silently, from the
    nearest LOD0 vertex of any material. A safe LOD SMD has only vertices that match."""
    lod_mesh, ref_mesh = lod_model.mesh, reference.mesh
    names = [m.name for m in reference.materials]
    for material in np.unique(lod_mesh.material_ids):
        ref_index = names.index(lod_model.materials[material].name)
        ref_vertices = np.unique(ref_mesh.triangles[ref_mesh.material_ids == ref_index])
        lod_vertices = np.unique(lod_mesh.triangles[lod_mesh.material_ids == material])
        p = lod_mesh.positions[lod_vertices][:, None] - ref_mesh.positions[ref_vertices][None]
        uv = lod_mesh.uvs[lod_vertices][:, None] - ref_mesh.uvs[ref_vertices][None]
        cos = np.einsum("ik,jk->ij", lod_mesh.normals[lod_vertices], ref_mesh.normals[ref_vertices])
        matches = (
            (np.sum(p * p, -1) <= 1e-4)
            & (np.linalg.norm(uv, axis=-1) <= 0.01)
            & (cos >= np.cos(np.radians(10)))
        )
        assert matches.any(axis=1).all(), (
            f"{np.count_nonzero(~matches.any(axis=1))} LOD vertices match no LOD0 vertex"
        )


def test_lod_command_on_the_source_goblin(corpus, tmp_path):
    ref = corpus / "source-goblin" / "Goblin_Reference.smd"
    anim = corpus / "source-goblin" / "Goblin_Anim.smd"
    out = tmp_path / "lods"
    code, _stdout, err = run(
        "lod", ref, "--anim", anim, "-o", out, "--ratios", "0.5,0.25", "--frames", "4", "-q"
    )
    assert code == 0, err
    facts = json.loads((out / "lods.json").read_text())
    levels = facts["levels"]
    assert [lv["level"] for lv in levels] == [0, 1, 2]
    assert facts["measured"] == "posed" and facts["animations"] == ["Goblin_Anim"]
    thresholds = [lv["source_threshold"] for lv in levels]
    assert thresholds == sorted(thresholds) and thresholds[1] > 0
    reference = meshreducer.load(ref)
    for lv in levels[1:]:
        path = out / lv["file"]
        lod_model = meshreducer.load(path)
        assert lod_model.mesh.triangle_count == lv["triangles"]
        # valid weights on the reference's bones, and the reference's materials only
        w = lod_model.mesh.bone_weights
        np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-6)
        assert lod_model.skeleton.names == reference.skeleton.names
        assert {m.name for m in lod_model.materials} <= {m.name for m in reference.materials}
        _every_vertex_matches_the_reference(lod_model, reference)
    # the QC fragment parses, names the reference and files that exist, in threshold order
    text = (out / "Goblin_Reference_lod.qc").read_text()
    assert text.count("$lod") == 2 and "$shadowlod" in text
    for lv in levels[1:]:
        assert f'$lod "{lv["source_threshold"]:.6g}"' in text
    blocks = _qc_blocks(out / "Goblin_Reference_lod.qc")
    assert len(blocks) == 3
    for words in blocks:
        assert words[-3] == "replacemodel" and words[-2] == ref.name and (out / words[-1]).is_file()
    # a second run refuses to write over the set; --force does
    code, _, err = run("lod", ref, "--anim", anim, "-o", out, "--ratios", "0.5,0.25", "-q")
    assert code == 2 and "exists" in err
    code, _, err = run(
        "lod", ref, "--anim", anim, "-o", out, "--ratios", "0.5", "--frames", "2", "-q", "--force"
    )
    assert code == 0, err


def test_lod_command_on_goldsrc_says_there_is_no_lod(corpus, tmp_path):
    ref = corpus / "goldsrc-dwarf" / "ref.SMD"
    code, stdout, err = run(
        "lod",
        ref,
        "--anim",
        corpus / "goldsrc-dwarf" / "run.SMD",
        "-o",
        tmp_path,
        "--levels",
        "1",
        "--frames",
        "2",
    )
    assert code == 0, err
    assert "GoldSrc has no $lod" in stdout
    assert "ref_lod1.SMD" in stdout or "ref_lod1.smd" in stdout
    assert not list(tmp_path.glob("*.qc"))
    assert meshreducer.load(next(tmp_path.glob("ref_lod1.*"))).format == "smd-goldsrc"


def test_lod_command_on_a_static_obj(corpus, tmp_path):
    code, stdout, err = run("lod", corpus / "bunny" / "bunny.obj", "-o", tmp_path, "--levels", "2")
    assert code == 0, err
    facts = json.loads((tmp_path / "lods.json").read_text())
    assert facts["measured"] == "bind pose" and len(facts["levels"]) == 3
    assert (tmp_path / "bunny_lod2.obj").is_file()
    assert "bunny_lod2.obj" in stdout


def test_chain_figures_are_the_posed_distance_of_each_level():
    from meshreducer.metrics import posed_distance

    model = bending_cylinder()
    chain = lod_chain(model, levels=2, samples=4_000, frames=3)
    for lod in chain[1:]:  # measured against LOD0's posed surfaces made once for the chain
        alone = posed_distance(model, lod.model, frames=3, samples=4_000)
        assert lod.hausdorff == alone["hausdorff"] and lod.rms == alone["rms"]
