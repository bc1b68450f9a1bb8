"""The renderer, checked against geometry computed independently on the CPU.

Images are rendered headless (EGL + Mesa llvmpipe, `gl_context` fixture) without multisampling where
pixels are compared with projected polygons, so a pixel is covered exactly when its centre is inside.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from meshreducer.model import Animation, Material, Mesh, Model, Skeleton
from meshreducer.render import Camera, Renderer, render_image
from meshreducer.render.renderer import BONE_COLOUR

BLACK = (0.0, 0.0, 0.0)
SIZE = (160, 120)

# A unit cube [0, 1]^3, counter-clockwise faces seen from outside.
CUBE_V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
CUBE_F = np.array(
    [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
     [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
)  # fmt: skip


def cube(material: Material | None = None) -> Model:
    normals = (CUBE_V - 0.5) / np.linalg.norm(CUBE_V - 0.5, axis=1, keepdims=True)
    mesh = Mesh(CUBE_V, normals, CUBE_V[:, :2], CUBE_F, np.zeros(12))
    return Model(mesh, [material or Material("white", diffuse=(1.0, 1.0, 1.0))])


def quad(material: Material) -> Model:
    """The square [-1, 1]^2 at z = 0 facing +z, uv (0, 0) at its bottom left corner."""
    v = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=float)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    mesh = Mesh(v, np.tile([0.0, 0.0, 1.0], (4, 1)), uv, [[0, 1, 2], [0, 2, 3]], [0, 0])
    return Model(mesh, [material])


FRONT = Camera.frame((-1, -1, 0), (1, 1, 0), yaw=0.0, pitch=0.0)  # looks at the quad straight on


# A bar along x from 0 to 2 (cross-section [-0.25, 0.25]^2) with 3 bones: a root at the origin, an
# elbow at x = 1 and a tip at x = 2 (for the overlay). Vertices at x = 0 follow the root, x = 2 the
# elbow, x = 1 half each.
def bar_model(angle: float = math.pi / 2) -> Model:
    ring = np.array([[-0.25, -0.25], [0.25, -0.25], [0.25, 0.25], [-0.25, 0.25]])
    positions = np.array([[x, y, z] for x in (0.0, 1.0, 2.0) for y, z in ring])
    tris = []
    for s in range(2):  # two segments, four sides each
        for k in range(4):
            a, b = 4 * s + k, 4 * s + (k + 1) % 4
            tris += [[a, b, b + 4], [a, b + 4, a + 4]]
    tris += [[0, 2, 1], [0, 3, 2], [8, 9, 10], [8, 10, 11]]  # end caps
    normals = positions - np.array([1.0, 0, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    ids = np.repeat([[0, 1], [0, 1], [1, 0]], 4, axis=0)
    weights = np.repeat([[1.0, 0.0], [0.5, 0.5], [1.0, 0.0]], 4, axis=0)
    mesh = Mesh(positions, normals, np.zeros((12, 2)), tris, np.zeros(len(tris)), ids, weights)
    skeleton = Skeleton(
        ["root", "elbow", "tip"], [-1, 0, 1], [[0, 0, 0], [1, 0, 0], [1, 0, 0]], np.zeros((3, 3))
    )
    model = Model(mesh, [Material("grey")], skeleton)
    rotations = np.zeros((2, 3, 3))
    rotations[1, 1, 2] = angle  # frame 1: the elbow turns about z
    translations = np.broadcast_to(skeleton.translations, (2, 3, 3))
    model.add_animations([Animation("bend", list(skeleton.names), skeleton.parents, translations, rotations)])
    return model


BAR_CAMERA = Camera.frame((-0.5, -0.5, -0.5), (2.5, 2.5, 0.5), yaw=0.0, pitch=0.0)


# -- independent CPU reference ------------------------------------------------------------------------


def euler_local(t, r) -> np.ndarray:
    """T · Rz · Ry · Rx, written out again here so the test does not trust the library's own."""
    rx, ry, rz = r
    cx, sx, cy, sy, cz, sz = (
        math.cos(rx),
        math.sin(rx),
        math.cos(ry),
        math.sin(ry),
        math.cos(rz),
        math.sin(rz),
    )
    m = np.eye(4)
    m[:3, :3] = (
        np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    )
    m[:3, 3] = t
    return m


def world(parents, translations, rotations) -> np.ndarray:
    out = np.zeros((len(parents), 4, 4))
    for i, p in enumerate(parents):  # parents come first in these tiny skeletons
        local = euler_local(translations[i], rotations[i])
        out[i] = local if p < 0 else out[p] @ local
    return out


def cpu_skin(model: Model, frame: int) -> np.ndarray:
    sk, anim, mesh = model.skeleton, model.animations[0], model.mesh
    ref = world(sk.parents, sk.translations, sk.rotations)
    pose = world(sk.parents, anim.translations[frame], anim.rotations[frame])
    skin = pose @ np.linalg.inv(ref)
    blend = np.einsum("nk,nkij->nij", mesh.bone_weights, skin[mesh.bone_ids])
    return np.einsum("nij,nj->ni", blend[:, :3, :3], mesh.positions) + blend[:, :3, 3]


def project(camera: Camera, points: np.ndarray, size=SIZE) -> np.ndarray:
    """Pixel coordinates (x right, y down; pixel centres at +0.5) of model-space points."""
    w, h = size
    clip = np.c_[points, np.ones(len(points))] @ camera.view_projection(w / h).astype(np.float64).T
    ndc = clip[:, :2] / clip[:, 3:4]
    return np.c_[(ndc[:, 0] + 1) / 2 * w, (1 - ndc[:, 1]) / 2 * h]


def polygon_mask(polygons, size=SIZE) -> np.ndarray:
    """Pixels whose centre is inside any of the convex polygons (pixel coordinates), either winding."""
    w, h = size
    px, py = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    mask = np.zeros((h, w), dtype=bool)
    for poly in polygons:
        poly = np.asarray(poly, dtype=np.float64)
        edges = [
            (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])
            for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True)
        ]
        mask |= np.all([e >= 0 for e in edges], axis=0) | np.all([e <= 0 for e in edges], axis=0)
    return mask


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain."""
    pts = sorted(map(tuple, points))

    def turn(o, a, b) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and turn(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]

    return np.array(half(pts) + half(reversed(pts)))


def covered(image: Image.Image) -> np.ndarray:
    """Pixels that are not the black background."""
    return np.asarray(image).max(axis=2) > 8


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


# -- camera (no GL) -----------------------------------------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(
    lo=st.tuples(*[st.floats(-100, 100)] * 3),
    extent=st.tuples(*[st.floats(0.01, 50)] * 3),
    yaw=st.floats(-360, 360),
    pitch=st.floats(-89, 89),
    up=st.sampled_from(["y", "z"]),
)
def test_framing_keeps_every_corner_of_the_box_in_view(lo, extent, yaw, pitch, up):
    lo = np.array(lo)
    hi = lo + np.array(extent)
    cam = Camera.frame(lo, hi, up_axis=up, yaw=yaw, pitch=pitch)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    clip = np.c_[corners, np.ones(8)] @ cam.view_projection(4 / 3).astype(np.float64).T
    ndc = clip[:, :3] / clip[:, 3:4]
    assert np.all(clip[:, 3] > 0)
    assert np.all(np.abs(ndc) <= 1.0 + 1e-4)
    assert np.linalg.norm(cam.eye() - cam.target) == pytest.approx(cam.distance, rel=1e-9)


def test_z_up_camera_shows_model_z_as_screen_up_and_y_up_shows_y():
    for up, axis in (("z", [0, 0, 1]), ("y", [0, 1, 0])):
        cam = Camera.frame((-1, -1, -1), (1, 1, 1), up_axis=up, yaw=37.0, pitch=0.0)
        p = project(cam, np.array([[0.0, 0, 0], axis]))
        assert p[1, 1] < p[0, 1] - 10  # higher on screen
        assert p[1, 0] == pytest.approx(p[0, 0], abs=1e-6)


def test_orbit_clamps_pitch_zoom_scales_distance_and_pan_keeps_distance_and_depth():
    cam = Camera.frame((0, 0, 0), (1, 1, 1))
    cam.orbit(10.0, 500.0)
    assert cam.pitch == 89.0 and cam.yaw == pytest.approx(40.0)
    d = cam.distance
    cam.zoom(0.5)
    assert cam.distance == pytest.approx(d / 2)
    before_target, before_eye = cam.target.copy(), cam.eye()
    cam.pan(0.25, 0.0)
    moved = cam.target - before_target
    view_dir = before_target - before_eye
    assert np.linalg.norm(moved) > 0 and abs(np.dot(moved, view_dir)) < 1e-9
    assert np.linalg.norm(cam.eye() - cam.target) == pytest.approx(cam.distance)


# -- renderer -----------------------------------------------------------------------------------------

gl = pytest.mark.gl


@gl
@pytest.mark.parametrize(("yaw", "pitch"), [(30.0, 20.0), (-70.0, -35.0), (0.0, 0.0)])
def test_cube_silhouette_covers_the_projected_corners_hull(gl_context, yaw, pitch):
    cam = Camera.frame((0, 0, 0), (1, 1, 1), yaw=yaw, pitch=pitch)
    image = render_image(cube(), size=SIZE, camera=cam, ctx=gl_context, samples=0, background=BLACK)
    expected = polygon_mask([convex_hull(project(cam, CUBE_V))])
    got = covered(image)
    assert got.sum() > 0.05 * got.size
    assert iou(got, expected) > 0.97
    assert abs(int(got.sum()) - int(expected.sum())) < 0.03 * expected.sum()


@gl
def test_wireframe_textured_and_both_differ_as_they_should(gl_context):
    images = {
        mode: np.asarray(
            render_image(cube(), size=SIZE, mode=mode, ctx=gl_context, samples=0, background=BLACK)
        )
        for mode in ("textured", "wireframe", "both")
    }
    masks = {mode: im.max(axis=2) > 8 for mode, im in images.items()}
    # The wireframe is lines only; the two filled modes cover the same silhouette (up to the outline's
    # line pixels, which may stick out by one).
    assert masks["wireframe"].sum() < 0.5 * masks["textured"].sum()
    assert iou(masks["textured"], masks["both"]) > 0.95
    # "both" = the shaded surface with dark lines on it: differs from "textured" exactly along the edges.
    changed = np.abs(images["both"].astype(int) - images["textured"].astype(int)).max(axis=2) > 40
    assert changed.sum() > 100
    assert (changed & masks["wireframe"]).sum() > 0.6 * changed.sum()


@gl
def test_both_draws_every_line_over_the_surface_without_z_fighting(gl_context):
    # A gently curved 8 x 8 grid seen at a slant: its inner edges lie exactly on the surface.
    n = 8
    xs = np.linspace(-1, 1, n + 1)
    v = np.array([[x, y, 0.3 * x * y] for y in xs for x in xs])
    cells = [j * (n + 1) + i for j in range(n) for i in range(n)]
    tris = [t for a in cells for t in ([a, a + 1, a + n + 2], [a, a + n + 2, a + n + 1])]
    grid = Model(
        Mesh(v, np.tile([0, 0, 1.0], (len(v), 1)), v[:, :2], tris, np.zeros(len(tris))), [Material("w")]
    )
    cam = Camera.frame((-1, -1, -0.3), (1, 1, 0.3), yaw=35.0, pitch=50.0)
    kwargs = {"size": SIZE, "camera": cam, "ctx": gl_context, "samples": 0, "background": BLACK}
    lines = covered(render_image(grid, mode="wireframe", **kwargs))
    surface = covered(render_image(grid, mode="textured", **kwargs))
    shaded = np.asarray(render_image(grid, mode="textured", **kwargs)).max(axis=2).astype(float)
    both = np.asarray(render_image(grid, mode="both", **kwargs)).max(axis=2).astype(float)
    on_surface = lines & surface
    assert on_surface.sum() > 500
    # Where the wireframe has a line, "both" is darkened at least halfway to the dark line colour (a
    # second line pass over the surface without depth offset loses ~40 % of them to z-fighting).
    darkened = both < 0.55 * shaded + 10
    assert (darkened & on_surface).sum() > 0.97 * on_surface.sum()
    near_lines = np.zeros_like(lines)  # lines grown by a pixel: the edges' soft fringe
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            near_lines |= np.roll(lines, (dy, dx), axis=(0, 1))
    assert (darkened & surface & ~near_lines).sum() < 0.01 * surface.sum()


@gl
def test_an_animation_frame_matches_the_cpu_skinned_silhouette_and_differs_from_the_reference(gl_context):
    model = bar_model()
    kwargs = {"size": SIZE, "camera": BAR_CAMERA, "ctx": gl_context, "samples": 0, "background": BLACK}
    reference = covered(render_image(model, **kwargs))
    posed = covered(render_image(model, animation="bend", frame=1, **kwargs))
    tri = model.mesh.triangles
    expected_ref = polygon_mask(project(BAR_CAMERA, model.mesh.positions)[tri])
    expected_posed = polygon_mask(project(BAR_CAMERA, cpu_skin(model, 1))[tri])
    assert iou(reference, expected_ref) > 0.95
    assert iou(posed, expected_posed) > 0.95
    assert iou(posed, reference) < 0.75


@gl
def test_explicit_bone_matrices_and_the_cpu_fallback_draw_the_same_pose(gl_context):
    model = bar_model(angle=-1.0)
    sk, anim = model.skeleton, model.animations[0]
    skin = world(sk.parents, anim.translations[1], anim.rotations[1]) @ np.linalg.inv(
        world(sk.parents, sk.translations, sk.rotations)
    )
    kwargs = {"size": SIZE, "camera": BAR_CAMERA, "samples": 0, "background": BLACK}
    gpu = covered(render_image(model, bone_matrices=skin, ctx=gl_context, **kwargs))
    expected = polygon_mask(project(BAR_CAMERA, cpu_skin(model, 1))[model.mesh.triangles])
    assert iou(gpu, expected) > 0.95

    renderer = Renderer(gl_context)
    renderer.max_capacity = 2  # the 3-bone skeleton no longer fits: skinned on the CPU
    gpu_model = renderer.upload(model)
    assert gpu_model.cpu_skinning
    fbo = gl_context.simple_framebuffer(SIZE)
    fbo.use()
    renderer.clear(BLACK)
    renderer.draw(gpu_model, BAR_CAMERA, SIZE, bone_matrices=skin)
    cpu = np.frombuffer(fbo.read(components=3), np.uint8).reshape(SIZE[1], SIZE[0], 3)[::-1].max(axis=2) > 8
    assert iou(cpu, gpu) > 0.99
    gpu_model.release()
    renderer.release()
    fbo.release()


def _write_two_colour_texture(path, fmt: str) -> None:
    im = Image.new("RGB", (32, 32), (230, 20, 20))  # top half red
    im.paste((20, 20, 230), (0, 16, 32, 32))  # bottom half blue
    if fmt == "BMP-P":
        im.convert("P", palette=Image.Palette.ADAPTIVE, colors=4).save(path, format="BMP")
    else:
        im.save(path, format=fmt)


@gl
@pytest.mark.parametrize(
    ("fmt", "suffix"), [("PNG", "png"), ("BMP-P", "bmp"), ("TGA", "tga"), ("JPEG", "jpg")]
)
def test_texture_colours_appear_the_right_way_up(gl_context, tmp_path, fmt, suffix):
    path = tmp_path / f"two.{suffix}"
    _write_two_colour_texture(path, fmt)
    model = quad(Material("tex", texture=path, texture_name=path.name))
    image = np.asarray(
        render_image(model, size=SIZE, camera=FRONT, ctx=gl_context, samples=0, background=BLACK)
    ).astype(int)
    (x0, y0), (x1, y1) = project(FRONT, np.array([[-1.0, 1, 0], [1.0, -1, 0]]))
    top = image[int(y0) + 4 : int((y0 + y1) / 2) - 4, int(x0) + 4 : int(x1) - 4].reshape(-1, 3)
    bottom = image[int((y0 + y1) / 2) + 4 : int(y1) - 4, int(x0) + 4 : int(x1) - 4].reshape(-1, 3)
    assert len(top) > 100 and len(bottom) > 100
    # Texture row 0 is the image's top; uv v = 1 is the quad's top (OBJ/SMD origin bottom left).
    assert np.all(top[:, 0] > 150) and np.all(top[:, 2] < 60)
    assert np.all(bottom[:, 2] > 150) and np.all(bottom[:, 0] < 60)


@gl
def test_a_texture_file_is_uploaded_once_per_path(gl_context, tmp_path):
    path = tmp_path / "t.png"
    _write_two_colour_texture(path, "PNG")
    renderer = Renderer(gl_context)
    a = renderer.upload(quad(Material("a", texture=path, texture_name="t.png")))
    b = renderer.upload(quad(Material("b", texture=tmp_path / "." / "t.png", texture_name="t.png")))
    assert a._surfaces[0].texture is b._surfaces[0].texture is not None
    renderer.release()


@gl
@pytest.mark.parametrize("unreadable", [False, True])
def test_a_missing_or_unreadable_texture_draws_a_checker(gl_context, tmp_path, unreadable):
    if unreadable:
        bad = tmp_path / "broken.png"
        bad.write_bytes(b"not an image")
        material = Material("m", texture=bad, texture_name="broken.png", diffuse=(0.5, 0.5, 0.5))
    else:
        material = Material("m", texture=None, texture_name="gone.png", diffuse=(0.5, 0.5, 0.5))
    image = np.asarray(
        render_image(quad(material), size=SIZE, camera=FRONT, ctx=gl_context, samples=0, background=BLACK)
    ).astype(int)
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    magenta = (r > 150) & (b > 150) & (g < 60)
    dark = (r < 40) & (g < 40) & (b < 40) & (r > 8)
    inside = covered(Image.fromarray(image.astype(np.uint8)))
    assert magenta.sum() > 0.3 * inside.sum() and dark.sum() > 0.3 * inside.sum()
    # Cells alternate: along a row across the quad the colour changes several times.
    row = magenta[SIZE[1] // 2]
    assert np.count_nonzero(np.diff(row[inside[SIZE[1] // 2]].astype(int))) >= 5


@gl
def test_an_untextured_material_is_drawn_in_its_diffuse_colour(gl_context):
    image = np.asarray(
        render_image(
            quad(Material("kd", diffuse=(0.1, 0.8, 0.3))),
            size=SIZE,
            camera=FRONT,
            ctx=gl_context,
            samples=0,
            background=BLACK,
        )
    ).astype(float)
    inside = image[covered(Image.fromarray(image.astype(np.uint8)))]
    ratio = inside / inside[:, 1:2]
    assert np.allclose(ratio.mean(axis=0), [0.1 / 0.8, 1.0, 0.3 / 0.8], atol=0.03)


@gl
def test_a_z_up_model_stands_upright(gl_context):
    # A post 2 units high along z, 0.2 wide.
    v = CUBE_V * [0.2, 0.2, 2.0]
    base = cube()
    heights = {}
    for up in ("z", "y"):
        model = Model(
            Mesh(v, base.mesh.normals, base.mesh.uvs, CUBE_F, np.zeros(12)), base.materials, up_axis=up
        )
        mask = covered(render_image(model, size=(120, 120), ctx=gl_context, samples=0, background=BLACK))
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        heights[up] = (rows[-1] - rows[0] + 1) / (cols[-1] - cols[0] + 1)
    assert heights["z"] > 3.0  # standing
    assert heights["y"] < 1.0  # the same post in a Y-up file lies along the view's depth or side


@gl
def test_bone_overlay_draws_the_posed_skeleton_on_top(gl_context):
    model = bar_model()
    kwargs = {"size": SIZE, "camera": BAR_CAMERA, "ctx": gl_context, "samples": 0, "background": BLACK}
    plain = np.asarray(render_image(model, animation="bend", frame=1, **kwargs)).astype(int)
    bones = np.asarray(render_image(model, animation="bend", frame=1, show_bones=True, **kwargs)).astype(int)
    yellow = np.abs(bones - np.array(BONE_COLOUR) * 255).max(axis=2) < 10
    assert (np.abs(bones - plain).max(axis=2) > 0).sum() == yellow.sum() > 20
    # Bent 90 degrees, the elbow -> tip bone runs from (1, 0, 0) to (1, 1, 0), inside the bar (drawn on
    # top, so visible) and not along the reference's (1, 0, 0) -> (2, 0, 0).
    ends = project(BAR_CAMERA, np.array([[1.0, 0, 0], [1.0, 1, 0], [2.0, 0, 0]]))
    ys, xs = np.nonzero(yellow)
    upper = ys < ends[0, 1] - 3
    assert upper.sum() > 5
    assert np.abs(xs[upper] - ends[1, 0]).max() <= 1.5
    assert not np.any((xs > ends[0, 0] + 3) & (np.abs(ys - ends[2, 1]) <= 1))


@gl
def test_a_frame_writes_only_the_bone_block(gl_context, monkeypatch):
    import moderngl

    renderer = Renderer(gl_context)
    skinned, static = renderer.upload(bar_model()), renderer.upload(cube())
    assert skinned.draw_calls == static.draw_calls == 1
    writes = []
    original = moderngl.Buffer.write
    monkeypatch.setattr(
        moderngl.Buffer,
        "write",
        lambda self, data, *a, **k: (writes.append(len(data)), original(self, data, *a, **k))[1],
    )
    fbo = gl_context.simple_framebuffer(SIZE)
    fbo.use()
    for _ in range(3):
        renderer.draw(skinned, BAR_CAMERA, SIZE, mode="both", bone_matrices=np.tile(np.eye(4), (3, 1, 1)))
        renderer.draw(static, BAR_CAMERA, SIZE, mode="both")
    assert writes == [3 * 64] * 3
    renderer.release()
    fbo.release()


@gl
def test_render_image_rejects_bad_arguments(gl_context):
    with pytest.raises(ValueError, match="mode"):
        render_image(cube(), size=(16, 16), mode="shaded", ctx=gl_context)
    with pytest.raises(ValueError, match="not both"):
        render_image(bar_model(), size=(16, 16), animation="bend", frame=1, time=0.1, ctx=gl_context)
    with pytest.raises(ValueError, match="size"):
        render_image(cube(), size=(0, 16), ctx=gl_context)


@gl
@pytest.mark.corpus
def test_goblin_renders_textured_and_animated(gl_context, corpus):
    import meshreducer

    folder = corpus / "source-goblin"
    model = meshreducer.load(folder / "Goblin_Reference.smd", animations=[folder / "Goblin_Anim.smd"])
    cam = Camera.frame(*model.mesh.bbox(), up_axis=model.up_axis)
    kwargs = {"size": (160, 160), "camera": cam, "ctx": gl_context, "background": BLACK}
    reference = np.asarray(render_image(model, **kwargs))
    moving = np.asarray(render_image(model, animation=0, frame=400, **kwargs))
    mask = reference.max(axis=2) > 8
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    assert mask.mean() > 0.1
    assert rows[-1] - rows[0] > 1.3 * (cols[-1] - cols[0])  # upright (a Z-up file), taller than wide
    # The goblin's skin is green in goblin.jpg: the textured image is mostly green-dominant.
    pixels = reference[mask].astype(int)
    assert np.mean(pixels[:, 1] > pixels[:, 2]) > 0.6
    assert np.abs(moving.astype(int) - reference.astype(int)).max(axis=2).astype(bool).mean() > 0.02


@gl
@pytest.mark.parametrize("mode", ["textured", "wireframe", "both"])
def test_an_empty_mesh_draws_only_the_background(gl_context, mode):
    image = render_image(
        Model(Mesh.empty(), []), size=(24, 16), mode=mode, ctx=gl_context, background=(0, 0.5, 1)
    )
    assert np.all(np.asarray(image) == [0, 128, 255])


@gl
def test_a_skeleton_beyond_128_bones_is_still_skinned_on_the_gpu(gl_context):
    bar = bar_model()
    many = 300
    ids = np.where(bar.mesh.bone_ids == 1, 250, bar.mesh.bone_ids)  # the elbow becomes bone 250
    mesh = Mesh(bar.mesh.positions, bar.mesh.normals, bar.mesh.uvs, bar.mesh.triangles, bar.mesh.material_ids,
                ids, bar.mesh.bone_weights)  # fmt: skip
    skeleton = Skeleton(
        [f"b{i}" for i in range(many)], np.full(many, -1), np.zeros((many, 3)), np.zeros((many, 3))
    )
    model = Model(mesh, bar.materials, skeleton)
    matrices = np.tile(np.eye(4), (many, 1, 1))
    matrices[250] = euler_local([1.0, 0, 0], [0, 0, 1.2]) @ euler_local(
        [-1.0, 0, 0], [0, 0, 0]
    )  # turn about x=1
    renderer = Renderer(gl_context)
    gpu = renderer.upload(model)
    assert not gpu.cpu_skinning and gpu.capacity >= many
    renderer.release()
    got = covered(
        render_image(model, bone_matrices=matrices, camera=BAR_CAMERA, size=SIZE, ctx=gl_context, samples=0,
                     background=BLACK)
    )  # fmt: skip
    blend = np.einsum("nk,nkij->nij", mesh.bone_weights, matrices[mesh.bone_ids])
    posed = np.einsum("nij,nj->ni", blend[:, :3, :3], mesh.positions) + blend[:, :3, 3]
    assert iou(got, polygon_mask(project(BAR_CAMERA, posed)[mesh.triangles])) > 0.95
    assert iou(got, polygon_mask(project(BAR_CAMERA, mesh.positions)[mesh.triangles])) < 0.8
