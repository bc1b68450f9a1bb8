"""Make MeshReducer's built-in sample model: a small textured, skinned lizard that walks.

    python tools/make_sample.py [-o FOLDER]

writes ``creature.npz`` (mesh, skin, skeleton, walk cycle) and ``creature.png`` (its texture) into
``src/meshreducer/sample/`` (or FOLDER), which `meshreducer.sample` loads. The sample exists so that a
newcomer can run every command (info, reduce, render, compare, the viewer) without a model of their
own, and so that tests have a real-looking character whose files we made and may ship (MIT, like the
rest of the package): no third-party asset, no licence to track.

Everything is made here in numpy, from a few named numbers, in the order of the functions below:

- `skeleton`: 20 bones, Z up (Source's convention), the creature facing -X so that the renderer's
  default camera (yaw 30) sees its right flank a little from the front; pelvis, spine, chest, neck,
  head, three tail bones, and three bones (upper, lower, foot) per leg;
- `body_shape`: one tapered tube with rounded ends from the snout to the tail tip, four legs (tubes
  bent at elbow/knee and flattened into feet), ellipsoid eyes, horns and a row of dorsal plates, each
  a closed part with counter-clockwise (outward) triangles;
- `cylindrical_uvs`: each tube unwrapped to a rectangle of the texture, `along` x `around`; the
  ring's wrap-around column repeats its first position with the other end's uv: a uv seam (one
  position, several uv records), as exporters write them;
- `skin_weights`: each vertex's influence by arc length along its part's bone chain, smoothstep
  blends across every joint, the skin over shoulders and hips partly on the upper leg bone, the
  heaviest 3 bones kept (Source's limit), rows summing to 1;
- `walk_cycle`: 41 frames at 30 fps, a diagonal lizard gait (legs in opposite pairs, spine and
  tail swinging side to side, a small body bob); frame 40 repeats frame 0, so it loops;
- `paint_texture`: 256 x 256 pixels, green scales with dark bands on the back, a cream belly, a
  mouth line and nostrils, yellow eyes with a slit pupil, ivory horns and plates.

Output is deterministic (a fixed seed for the little randomness of the scales, a fixed date in the
npz's zip entries): running this script again rebuilds the shipped files byte for byte, which
``tests/test_sample.py`` checks (on the same zlib and Pillow builds: another zlib may pack the same
data differently).
"""

from __future__ import annotations

import argparse
import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "src" / "meshreducer" / "sample"
SEED = 2017
TEXTURE_SIZE = 256
FRAMES = 41  # 40 distinct poses + the first one again
FPS = 30.0

# --- skeleton -----------------------------------------------------------------------------------------

# name, parent, bind position in model space (Z up, facing -X, the creature's left is -Y).
# Every bone's bind rotation is zero: bone axes are the model's axes, which keeps the walk cycle's
# angles readable (ry swings a leg forward and back, rz turns the spine and tail sideways).
BONES: list[tuple[str, str | None, tuple[float, float, float]]] = [
    ("pelvis", None, (2.0, 0.0, 12.5)),
    ("spine", "pelvis", (-6.0, 0.0, 12.8)),
    ("chest", "spine", (-16.0, 0.0, 13.0)),
    ("neck", "chest", (-25.0, 0.0, 14.0)),
    ("head", "neck", (-32.0, 0.0, 15.0)),
    ("tail1", "pelvis", (10.0, 0.0, 11.5)),
    ("tail2", "tail1", (22.0, 0.0, 9.0)),
    ("tail3", "tail2", (34.0, 0.0, 6.0)),
]
for _side, _y in (("L", -1.0), ("R", 1.0)):
    BONES += [
        (f"upperarm_{_side}", "chest", (-16.0, 5.5 * _y, 11.5)),
        (f"forearm_{_side}", f"upperarm_{_side}", (-15.5, 12.5 * _y, 9.0)),
        (f"hand_{_side}", f"forearm_{_side}", (-15.0, 13.0 * _y, 2.4)),
        (f"thigh_{_side}", "pelvis", (4.0, 5.5 * _y, 11.5)),
        (f"shin_{_side}", f"thigh_{_side}", (6.5, 13.0 * _y, 8.5)),
        (f"foot_{_side}", f"shin_{_side}", (5.0, 13.5 * _y, 2.4)),
    ]
NAMES = [b[0] for b in BONES]
BONE = {name: i for i, name in enumerate(NAMES)}
WORLD = np.array([b[2] for b in BONES])


def skeleton() -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """(names, parents, translations relative to the parent, rotations) of the bind pose."""
    parents = np.array([-1 if p is None else BONE[p] for _, p, _ in BONES], dtype=np.int32)
    translations = WORLD - np.where(parents[:, None] >= 0, WORLD[np.maximum(parents, 0)], 0.0)
    return list(NAMES), parents, translations, np.zeros_like(translations)


# --- body shape ---------------------------------------------------------------------------------------


@dataclass
class Tube:
    """A closed tube: rings of `segments` + 1 vertices (the last repeats the first position) and a pole
    vertex per segment at each end. `along` (0 at the start pole, 1 at the end pole) and `around`
    (0 = 1 at the seam) are each vertex's place on the tube; `arc` is its arc length from the start."""

    positions: np.ndarray  # (V, 3)
    along: np.ndarray  # (V,)
    around: np.ndarray  # (V,)
    arc: np.ndarray  # (V,)
    triangles: np.ndarray  # (T, 3)


def catmull_rom(points: np.ndarray, samples: int) -> np.ndarray:
    """`samples` points of the uniform Catmull-Rom spline through `points` (K, D), ends included."""
    p = np.concatenate([2 * points[:1] - points[1:2], points, 2 * points[-1:] - points[-2:-1]])
    t = np.linspace(0.0, len(points) - 1, samples)
    i = np.minimum(t.astype(np.int64), len(points) - 2)
    f = (t - i)[:, None]
    p0, p1, p2, p3 = p[i], p[i + 1], p[i + 2], p[i + 3]
    return 0.5 * (
        2 * p1 + (p2 - p0) * f + (2 * p0 - 5 * p1 + 4 * p2 - p3) * f**2 + (3 * p1 - p0 - 3 * p2 + p3) * f**3
    )


def rounded(x: np.ndarray, length: float) -> np.ndarray:
    """Radius factor of an elliptic end cap: 0 at x = 0, 1 from x = length on."""
    t = np.clip(x / length, 0.0, 1.0)
    return np.sqrt(1.0 - (1.0 - t) ** 2)


def make_tube(
    control: np.ndarray,
    half_width: np.ndarray,
    half_height: np.ndarray,
    side: tuple[float, float, float],
    rings: int,
    segments: int,
    caps: tuple[float, float],
    belly: float = 1.0,
) -> Tube:
    """A tube along the spline through `control` (K, 3), its elliptic cross-section's half axes
    interpolated from `half_width` / `half_height` (K,) at the control points; `side` seeds the
    width axis (the frames are rotation minimising), `caps` are the lengths of the rounded ends,
    `belly` scales the lower half of the section (a flatter belly)."""
    dense = catmull_rom(np.column_stack([control, half_width, half_height]), 2000)
    step = np.linalg.norm(np.diff(dense[:, :3], axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(step)])
    length = arc[-1]
    s = length * np.arange(rings + 2) / (rings + 1)  # poles at both ends, rings between
    centre = np.column_stack([np.interp(s, arc, dense[:, k]) for k in range(3)])
    a = np.interp(s, arc, dense[:, 3]) * rounded(s, caps[0]) * rounded(length - s, caps[1])
    b = np.interp(s, arc, dense[:, 4]) * rounded(s, caps[0]) * rounded(length - s, caps[1])
    tangent = np.gradient(centre, s, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    width_axis = np.empty_like(tangent)
    w = np.asarray(side, dtype=np.float64)
    for i, t in enumerate(tangent):  # rotation-minimising frames: project the previous axis
        w = w - np.dot(w, t) * t
        w /= np.linalg.norm(w)
        width_axis[i] = w
    height_axis = np.cross(tangent, width_axis)

    around = np.arange(segments + 1) / segments  # the last column is the seam's copy of the first
    theta = -np.pi / 2 + 2 * np.pi * around  # around = 0: the bottom (-height axis)
    cos, sin = np.cos(theta), np.sin(theta)
    lower = np.where(sin < 0, belly, 1.0)
    ring = slice(1, rings + 1)
    grid = (
        centre[ring, None, :]
        + (a[ring, None] * cos)[..., None] * width_axis[ring, None, :]
        + (b[ring, None] * sin * lower)[..., None] * height_axis[ring, None, :]
    )
    grid[:, -1] = grid[:, 0]  # the seam: the same position, bit for bit, with around = 1
    cols = segments + 1
    positions = [grid.reshape(-1, 3)]
    along = [np.repeat(s[ring] / length, cols)]
    around_v = [np.tile(around, rings)]
    arc_v = [np.repeat(s[ring], cols)]
    pole_around = (np.arange(segments) + 0.5) / segments
    for end in (0, rings + 1):  # one pole vertex per segment, each with its own uv
        positions.append(np.repeat(centre[end][None], segments, axis=0))
        along.append(np.full(segments, s[end] / length))
        around_v.append(pole_around)
        arc_v.append(np.full(segments, s[end]))

    index = np.arange(rings * cols).reshape(rings, cols)
    j = np.arange(segments)
    quads_a, quads_b = index[:-1, :-1], index[:-1, 1:]
    quads_c, quads_d = index[1:, :-1], index[1:, 1:]
    # (i, j) -> (i, j + 1) -> (i + 1, j) turns counter-clockwise seen from outside the tube
    tris = [
        np.stack([quads_a, quads_b, quads_c], axis=-1).reshape(-1, 3),
        np.stack([quads_b, quads_d, quads_c], axis=-1).reshape(-1, 3),
    ]
    start_pole = rings * cols + j
    end_pole = rings * cols + segments + j
    tris.append(np.column_stack([start_pole, index[0, j + 1], index[0, j]]))
    tris.append(np.column_stack([end_pole, index[-1, j], index[-1, j + 1]]))
    return Tube(
        np.concatenate(positions),
        np.concatenate(along),
        np.concatenate(around_v),
        np.concatenate(arc_v),
        np.concatenate(tris).astype(np.int64),
    )


# The body's centreline from the snout (start) to the tail tip (end), and its section's half axes.
BODY_CONTROL = np.array(
    [
        (-46.0, 0, 13.4),
        (-41.0, 0, 14.6),
        (-35.0, 0, 15.6),
        (-28.0, 0, 14.6),
        (-19.0, 0, 13.6),
        (-6.0, 0, 13.0),
        (5.0, 0, 12.8),
        (15.0, 0, 11.2),
        (26.0, 0, 8.6),
        (37.0, 0, 5.8),
        (47.0, 0, 4.4),
        (57.0, 0, 4.6),
    ]
)
BODY_WIDTH = np.array([2.2, 3.2, 3.9, 2.9, 5.9, 7.2, 6.2, 4.5, 3.1, 2.0, 1.1, 0.4])
BODY_HEIGHT = np.array([1.5, 2.5, 3.3, 2.9, 5.2, 5.6, 5.2, 4.0, 2.7, 1.8, 1.0, 0.4])


def leg_control(front: bool, y: float) -> tuple[np.ndarray, np.ndarray]:
    """(centreline from inside the body to the toe tip, half axes) of one leg, `y` = -1 left, 1 right."""
    side = "L" if y < 0 else "R"
    names = ("upperarm", "forearm", "hand") if front else ("thigh", "shin", "foot")
    top, mid, low = (WORLD[BONE[f"{n}_{side}"]] for n in names)
    start = top + np.array([0.0, -2.5 * y, 1.5])
    toe = low + np.array([-4.8, 0.6 * y, -2.0])
    control = np.array([start, top, mid, low, toe])
    radius = np.array([2.7, 2.8, 2.0, 1.5, 1.0]) if front else np.array([3.2, 3.4, 2.2, 1.6, 1.1])
    return control, radius


def flatten_foot(tube: Tube, ankle_arc: float, sole: float = 0.2) -> None:
    """Squash the part of a leg past the ankle into a flat foot whose sole rests at z = `sole`."""
    past = np.clip((tube.arc - ankle_arc + 1.0) / 2.5, 0.0, 1.0)
    past = past * past * (3 - 2 * past)
    p = tube.positions
    bottom = p[:, 2].min()
    z = sole + (p[:, 2] - bottom) * (1.0 - 0.45 * past)
    p[:, 2] = np.where(past > 0, z * past + p[:, 2] * (1 - past), p[:, 2])


@dataclass
class Part:
    tube: Tube
    uv_rect: tuple[float, float, float, float]  # u0, v0, u1, v1: `along` runs along u, `around` along v
    chain: list[tuple[str, float]]  # bones of the part and the arc length where each one starts
    blend: float  # half width of the blend across each joint, in arc length
    on_body: float | None = None  # a plate: skinned rigidly as the body is at this arc length


def arc_at(tube: Tube, point: np.ndarray) -> float:
    """Arc length of the tube's ring centre nearest to `point` (where a joint crosses the tube)."""
    rings = tube.along < 1.0
    centres = {}
    for a, p in zip(tube.arc[rings], tube.positions[rings], strict=True):
        centres.setdefault(round(float(a), 9), []).append(p)
    arcs = np.array(list(centres))
    mids = np.array([np.mean(v, axis=0) for v in centres.values()])
    return float(arcs[np.argmin(np.linalg.norm(mids - point, axis=1))])


# Texture regions (u0, v0, u1, v1); uv (0, 0) is the image's bottom left corner.
BODY_RECT = (0.0, 0.42, 1.0, 1.0)
LEG_RECT = (0.0, 0.08, 0.74, 0.38)
EYE_RECT = (0.80, 0.24, 0.98, 0.38)
HORN_RECT = (0.80, 0.04, 0.98, 0.18)


def body_shape() -> list[Part]:
    """Every part of the creature, in the bind pose, with its texture rectangle and bone chain."""
    parts = []
    body = make_tube(BODY_CONTROL, BODY_WIDTH, BODY_HEIGHT, (0, 1, 0), 56, 20, (2.6, 1.2), belly=0.85)
    # Each bone's stretch of the body, from the snout, starts at the joint it shares with the previous
    # one: the head runs from the snout to its own origin, the neck from there to the neck's origin,
    # ..., the pelvis from the spine's origin to tail1's, each tail bone from its own origin on.
    stretches = [
        ("head", None),
        ("neck", "head"),
        ("chest", "neck"),
        ("spine", "chest"),
        ("pelvis", "spine"),
        ("tail1", "tail1"),
        ("tail2", "tail2"),
        ("tail3", "tail3"),
    ]
    chain = [(bone, 0.0 if joint is None else arc_at(body, WORLD[BONE[joint]])) for bone, joint in stretches]
    parts.append(Part(body, BODY_RECT, chain, 4.0))
    for front in (True, False):
        for y in (-1.0, 1.0):
            side = "L" if y < 0 else "R"
            control, radius = leg_control(front, y)
            leg = make_tube(control, radius, radius, (1, 0, 0), 14, 10, (1.0, 1.2))
            names = ("upperarm", "forearm", "hand") if front else ("thigh", "shin", "foot")
            bones = [f"{n}_{side}" for n in names]
            chain = [("chest" if front else "pelvis", 0.0)] + [
                (b, arc_at(leg, WORLD[BONE[b]])) for b in bones
            ]
            flatten_foot(leg, chain[-1][1])
            parts.append(Part(leg, LEG_RECT, chain, 2.4))
    for y in (-1.0, 1.0):
        centre = np.array([-38.4, 2.45 * y, 16.3])
        axis = np.array([0.0, 1.0 * y, 0.25])
        control = np.array([centre - 1.1 * axis, centre, centre + 1.1 * axis])
        eye = make_tube(control, np.full(3, 1.25), np.full(3, 1.25), (1, 0, 0), 6, 10, (1.1, 1.1))
        parts.append(Part(eye, EYE_RECT, [("head", 0.0)], 1.0))
        base = np.array([-33.5, 1.9 * y, 17.0])
        control = base + np.array([(0.0, 0.0, 0.0), (2.0, 0.6 * y, 2.0), (5.0, 1.0 * y, 3.0)])
        horn = make_tube(
            control, np.array([0.8, 0.55, 0.25]), np.array([0.8, 0.55, 0.25]), (0, 1, 0), 6, 6, (0.5, 0.4)
        )
        parts.append(Part(horn, HORN_RECT, [("head", 0.0)], 1.0))
    body_points = body.positions
    for x in np.linspace(-24.0, 36.0, 11):
        top = body_points[np.abs(body_points[:, 0] - x) < 1.2, 2].max()  # the back's height at x
        size = float(np.interp(x, [-24, 0, 36], [1.0, 1.45, 0.6]))
        control = np.array(
            [
                (x + 0.3, 0, top - 1.0),
                (x + 0.6 * size, 0, top + 0.8 * size),
                (x + 1.4 * size, 0, top + 2.2 * size),
            ]
        )
        plate = make_tube(
            control,
            np.array([0.35, 0.28, 0.1]) * size,
            np.array([1.3, 0.9, 0.3]) * size,
            (0, 1, 0),
            4,
            6,
            (0.3, 0.3),
        )
        parts.append(Part(plate, HORN_RECT, [], 0.0, on_body=arc_at(body, np.array([x, 0.0, top]))))
    return parts


# --- uv unwrap ----------------------------------------------------------------------------------------


def cylindrical_uvs(tube: Tube, rect: tuple[float, float, float, float]) -> np.ndarray:
    """uvs of a tube unwrapped into `rect`: u along the tube, v around it (the seam at v = v0 = v1)."""
    u0, v0, u1, v1 = rect
    return np.column_stack([u0 + tube.along * (u1 - u0), v0 + tube.around * (v1 - v0)])


# --- skin weights -------------------------------------------------------------------------------------


def smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def chain_weights(arc: np.ndarray, chain: list[tuple[str, float]], blend: float) -> np.ndarray:
    """(V, B) influences along a bone chain: bone k owns [start_k, start_k+1), fading in and out over
    `blend` either side of each joint (a partition of unity where joints are 2 `blend` apart or more)."""
    w = np.zeros((len(arc), len(NAMES)))
    starts = [s for _, s in chain] + [np.inf]
    for k, (bone, start) in enumerate(chain):
        rise = np.ones_like(arc) if k == 0 else smoothstep((arc - start + blend) / (2 * blend))
        fall = (
            np.ones_like(arc)
            if k == len(chain) - 1
            else 1.0 - smoothstep((arc - starts[k + 1] + blend) / (2 * blend))
        )
        w[:, BONE[bone]] += rise * fall
    return w


# The flank around each shoulder and hip follows the leg in part: (upper leg bone, reach, share).
FLANKS = [(f"{bone}_{side}", 6.0, 0.45) for bone in ("upperarm", "thigh") for side in ("L", "R")]


def flank_weights(positions: np.ndarray) -> np.ndarray:
    """(V, B) extra influence of the upper leg bones on the body near their joints, so that the skin
    over a shoulder or hip moves with the leg (these vertices then have 3 links)."""
    w = np.zeros((len(positions), len(NAMES)))
    for bone, reach, share in FLANKS:
        distance = np.linalg.norm(positions - WORLD[BONE[bone]], axis=1)
        w[:, BONE[bone]] = share * (1.0 - smoothstep(distance / reach))
    return w


def skin_weights(parts: list[Part], links: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) bone ids and weights of every vertex, heaviest first, rows summing to 1."""
    body = parts[0]
    rows = []
    for part in parts:
        if part.on_body is not None:  # a plate: rigidly on the body bones where it stands
            one = chain_weights(np.array([part.on_body]), body.chain, body.blend)
            rows.append(np.repeat(one, len(part.tube.positions), axis=0))
        else:
            w = chain_weights(part.tube.arc, part.chain, part.blend)
            if part is body:
                w += flank_weights(part.tube.positions)
            rows.append(w)
    w = np.concatenate(rows)
    w /= w.sum(axis=1, keepdims=True)
    ids = np.argsort(-w, axis=1, kind="stable")[:, :links]
    weights = np.take_along_axis(w, ids, axis=1)
    weights[weights < 0.02] = 0.0  # no slivers of influence (studiomdl drops tiny links too)
    weights /= weights.sum(axis=1, keepdims=True)
    ids[weights == 0.0] = 0
    return ids, weights


# --- normals ------------------------------------------------------------------------------------------


def vertex_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted face normals summed over every vertex at the same position (across uv seams)."""
    _, weld = np.unique(positions, axis=0, return_inverse=True)
    weld = weld.reshape(-1)
    p = positions[triangles]
    face = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    acc = np.zeros((weld.max() + 1, 3))
    for c in range(3):
        np.add.at(acc, weld[triangles[:, c]], face)
    n = acc[weld]
    return n / np.linalg.norm(n, axis=1, keepdims=True)


# --- walk cycle ---------------------------------------------------------------------------------------


def walk_cycle(translations: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, B, 3) local translations and rotations of a looping walk, frames 0 .. FRAMES - 1."""
    f = FRAMES - 1
    phase = 2 * np.pi * np.arange(FRAMES) / f
    tr = np.repeat(translations[None], FRAMES, axis=0)
    rot = np.repeat(rotations[None], FRAMES, axis=0)
    sin, cos = np.sin, np.cos
    # the body: a bob twice per stride, the spine and tail in a travelling S-wave, the head steadier
    tr[:, BONE["pelvis"], 2] += 0.5 * cos(2 * phase)
    rot[:, BONE["pelvis"], 2] = 0.10 * sin(phase)
    rot[:, BONE["pelvis"], 0] = 0.04 * sin(phase)
    rot[:, BONE["spine"], 2] = -0.10 * sin(phase - 0.3)
    rot[:, BONE["chest"], 2] = -0.12 * sin(phase - 0.5)
    rot[:, BONE["neck"], 2] = 0.10 * sin(phase - 0.8)
    rot[:, BONE["head"], 2] = 0.08 * sin(phase - 1.1)
    rot[:, BONE["head"], 1] = 0.05 * sin(2 * phase)
    for k, amp in enumerate((0.16, 0.21, 0.26)):
        rot[:, BONE[f"tail{k + 1}"], 2] = amp * sin(phase - 1.0 - 0.9 * k)
    # legs: diagonal pairs (front left with hind right) half a stride apart. Ry swings a leg (a
    # positive angle moves the foot forward, to -X); while it swings forward (cos > 0) it is lifted
    # by abducting the upper bone about X and bending the lower one back under it.
    for side, y in (("L", -1.0), ("R", 1.0)):
        for front, upper, lower, foot in (
            (True, "upperarm", "forearm", "hand"),
            (False, "thigh", "shin", "foot"),
        ):
            offset = 0.0 if (front == (side == "L")) else np.pi
            psi = phase + offset
            lift = np.maximum(0.0, cos(psi)) ** 1.5
            swing = 0.42 * sin(psi) if front else 0.48 * sin(psi)
            rot[:, BONE[f"{upper}_{side}"], 1] = swing
            rot[:, BONE[f"{upper}_{side}"], 0] = 0.38 * lift * y
            rot[:, BONE[f"{lower}_{side}"], 0] = -0.30 * lift * y
            rot[:, BONE[f"{lower}_{side}"], 1] = 0.15 * lift
            rot[:, BONE[f"{foot}_{side}"], 1] = -swing * 0.7 - 0.3 * lift
    tr[-1], rot[-1] = tr[0], rot[0]  # the loop's last frame is its first, exactly
    return tr, rot


# --- texture ------------------------------------------------------------------------------------------


def scale_cells(u: np.ndarray, v: np.ndarray, width: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """(distance to the cell's edge in 0..1, cell id) of a brick-offset grid of rounded scales."""
    row = np.floor(v / height)
    x = u / width + 0.5 * (row % 2)
    col = np.floor(x)
    fx, fy = x - col - 0.5, v / height - row - 0.5
    d = np.sqrt((2 * fx) ** 2 + (2 * fy) ** 2 * 1.3)
    return np.clip(1.0 - d, 0.0, 1.0), row * 1000 + col


def paint_texture(rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) uint8 image, row 0 at the top (v = 1)."""
    n = TEXTURE_SIZE
    v, u = np.meshgrid(1.0 - (np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n, indexing="ij")
    image = np.zeros((n, n, 3))
    image[:] = (0.33, 0.45, 0.25)
    tint = rng.uniform(-0.06, 0.06, size=4096)

    def skin(
        along: np.ndarray, around: np.ndarray, cell_w: float, cell_h: float, belly_width: float
    ) -> np.ndarray:
        """Scales coloured green on the back and cream on the belly (around 0 / 1 = the belly)."""
        edge, cell = scale_cells(along, around, cell_w, cell_h)
        from_belly = np.minimum(around, 1.0 - around)  # 0 at the belly's middle, 0.5 on the back
        belly = 1.0 - smoothstep((from_belly - belly_width) / 0.10)
        back = np.array([0.30, 0.52, 0.22])
        under = np.array([0.86, 0.80, 0.55])
        colour = back * (1 - belly[..., None]) + under * belly[..., None]
        colour = colour * (1.0 + tint[(cell.astype(np.int64)) % len(tint)][..., None])
        return colour * (0.72 + 0.28 * smoothstep(edge / 0.35))[..., None]

    def region(rect: tuple[float, float, float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        u0, v0, u1, v1 = rect
        inside = (u >= u0 - 0.01) & (u <= u1 + 0.01) & (v >= v0 - 0.01) & (v <= v1 + 0.01)
        return inside, np.clip((u - u0) / (u1 - u0), 0, 1), np.clip((v - v0) / (v1 - v0), 0, 1)

    # body: along 0 = snout, 1 = tail tip
    inside, along, around = region(BODY_RECT)
    colour = skin(along, around, 0.018, 0.055, 0.10)
    from_back = np.abs(around - 0.5)  # 0 on the spine
    wave = 0.012 * np.sin(around * 40.0)
    bands = (np.sin((along + wave) * 2 * np.pi * 9.0 - 1.0) > 0.35) & (along > 0.22) & (from_back < 0.22)
    colour = np.where(bands[..., None], colour * 0.45, colour)
    colour = np.where(((from_back < 0.03) & (along > 0.18))[..., None], colour * 0.7, colour)
    head = along < 0.14
    mouth = head & (np.abs(from_back - 0.31) < 0.012) & (along < 0.10)
    colour = np.where(mouth[..., None], (0.15, 0.07, 0.05), colour)
    nostril = np.hypot((along - 0.012) / 0.006, (from_back - 0.13) / 0.02) < 1.0
    colour = np.where(nostril[..., None], (0.08, 0.06, 0.04), colour)
    image[inside] = colour[inside]

    # legs: along 0 = inside the body, 1 = the toe tip; darker towards the claws
    inside, along, around = region(LEG_RECT)
    colour = skin(along, around, 0.03, 0.08, -0.02)
    colour = colour * (1.0 - 0.35 * smoothstep((along - 0.75) / 0.2))[..., None]
    claws = along > 0.93
    colour = np.where(claws[..., None], (0.12, 0.10, 0.08), colour)
    image[inside] = colour[inside]

    # eyes: along 0 = inside the head, 1 = the pupil's pole
    inside, along, around = region(EYE_RECT)
    iris = np.array([0.95, 0.72, 0.15]) * (0.75 + 0.25 * np.cos(around * 2 * np.pi * 12))[..., None]
    slit = (along > 0.72) & (np.abs(np.sin(around * 2 * np.pi)) < 0.28 + 1.2 * (along - 0.72))
    colour = np.where(slit[..., None], (0.03, 0.02, 0.02), iris)
    colour = np.where((along < 0.55)[..., None], (0.10, 0.08, 0.05), colour)
    image[inside] = colour[inside]

    # horns and plates: ivory, darker at the base
    inside, along, around = region(HORN_RECT)
    colour = np.array([0.92, 0.86, 0.70]) * (0.55 + 0.45 * smoothstep(along / 0.6))[..., None]
    image[inside] = colour[inside]
    return np.round(np.clip(image, 0.0, 1.0) * 255).astype(np.uint8)


# --- output -------------------------------------------------------------------------------------------


MICRO = 1_000_000  # stored numbers are integers of millionths: exactly the 6 decimals an SMD exporter writes


def micro(values: np.ndarray) -> np.ndarray:
    """`values` rounded to 6 decimals, as int32 millionths (the loader divides by 1e6: the same double as
    reading the decimal, so the SMD files written from the sample read back bit for bit)."""
    return np.round(np.asarray(values, dtype=np.float64) * MICRO).astype(np.int32)


def micro_weights(weights: np.ndarray) -> np.ndarray:
    """Rows of weights as int32 millionths that sum to exactly 1,000,000 (largest remainders round up)."""
    scaled = weights * MICRO
    out = np.floor(scaled).astype(np.int64)
    short = MICRO - out.sum(axis=1)
    order = np.argsort(-(scaled - out), axis=1, kind="stable")
    for k in range(weights.shape[1]):
        out[np.arange(len(out)), order[:, k]] += short > k
    return out.astype(np.int32)


def build() -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The sample's arrays (as stored in the npz) and its texture image."""
    rng = np.random.default_rng(SEED)
    names, parents, translations, rotations = skeleton()
    parts = body_shape()
    positions, uvs, triangles = [], [], []
    offset = 0
    for part in parts:
        positions.append(part.tube.positions)
        uvs.append(cylindrical_uvs(part.tube, part.uv_rect))
        triangles.append(part.tube.triangles + offset)
        offset += len(part.tube.positions)
    p = micro(np.concatenate(positions))
    t = np.concatenate(triangles)
    normals = vertex_normals(p / MICRO, t)
    ids, weights = skin_weights(parts)
    anim_t, anim_r = walk_cycle(translations, rotations)
    arrays = {
        "positions": p,
        "normals": micro(normals),
        "uvs": micro(np.concatenate(uvs)),
        "triangles": t.astype(np.uint16),
        "bone_ids": ids.astype(np.uint8),
        "bone_weights": micro_weights(weights),
        "bone_names": np.array(names),
        "bone_parents": parents.astype(np.int8),
        "bone_translations": micro(translations),
        "bone_rotations": micro(rotations),
        "walk_translations": micro(anim_t),
        "walk_rotations": micro(anim_r),
        "walk_fps": np.array(FPS),
    }
    return arrays, paint_texture(rng)


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """np.savez_compressed's format with fixed zip metadata (date, system, permissions): same bytes
    for the same arrays."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, array in arrays.items():
            data = io.BytesIO()
            np.lib.format.write_array(data, np.asarray(array, order="C"), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.create_system = 3
            info.external_attr = 0o644 << 16
            archive.writestr(info, data.getvalue(), compress_type=zipfile.ZIP_DEFLATED, compresslevel=9)
    path.write_bytes(buffer.getvalue())


def generate(folder: Path = OUTPUT) -> dict[str, Path]:
    """Write creature.npz and creature.png into `folder`; their paths by kind ("mesh", "texture")."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    arrays, image = build()
    paths = {"mesh": folder / "creature.npz", "texture": folder / "creature.png"}
    write_npz(paths["mesh"], arrays)
    png = io.BytesIO()
    Image.fromarray(image, "RGB").save(png, format="PNG", optimize=True)
    paths["texture"].write_bytes(png.getvalue())
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", type=Path, default=OUTPUT, help="folder to write into")
    args = parser.parse_args(argv)
    arrays, _ = build()
    paths = generate(args.output)
    print(
        f"{len(arrays['bone_names'])} bones, {len(arrays['triangles'])} triangles, "
        f"{len(arrays['positions'])} vertices, {len(arrays['walk_rotations'])} frames"
    )
    for path in paths.values():
        print(f"{path}: {path.stat().st_size:,} bytes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
