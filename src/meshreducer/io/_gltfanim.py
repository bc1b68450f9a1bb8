"""glTF animations -> Animation: every skeleton bone on the union of the channels' key times.

Each channel is evaluated at every key time of the animation (the union of its samplers' inputs),
exactly as the glTF 2.0 spec (appendix C) defines its curve, so nothing is lost:

- LINEAR translations and scales are linear and rotations slerp (shorter arc) between keys; sampled
  at extra times, a linear track stays the same polyline and a slerp the same arcs, so the evaluator
  (which interpolates the same way) draws the file's curve.
- STEP holds each key until the next: stored as a jump, the key time given twice (left value, then
  right value; `Animation.times`). A sampler input that repeats a time is a jump the same way.
- CUBICSPLINE: p(u) = (2u³ - 3u² + 1) v_k + (u³ - 2u² + u) t_d b_k + (-2u³ + 3u²) v_k+1
  + (u³ - u²) t_d a_k+1, t_d the key interval, a/b the in/out tangents; rotations normalised after.
  A cubic is no polyline: each interval is sampled at n evenly spaced sub-keys, n from the error of
  linear playback between them, at most h² max|x''| / 8 for sub-keys h apart: x = p for translations
  and scales (|p''| exactly, at an end of the interval; relative to the track's largest value), x =
  p / |p| for rotations (from second differences, x 2; 1e-6 rad), within `CUBIC_TOLERANCE`, and at
  most `MAX_SUBKEYS` (one warning when that is not enough). Measured (tests, 2,000 random tracks of 6
  keys 1/30-0.5 s apart, tangents the keys' slopes +-50 %, played back by `anim`): largest error
  9.99e-7 of the track's size for translations, 7.3e-7 rad for rotations; median 305 (translations)
  and 638 (rotations) sub-keys per interval on such sparse, strongly curved keys, far fewer on the
  dense keys exporters write (sub-keys grow with the interval: n ~ interval x sqrt(|p''(t)|)).
- Before its first key a channel holds the first value, after its last the last (spec). Keys at
  negative times are not played: the animation starts at 0 (a key there is added when the first is
  later, which changes nothing and lets evenly spaced keys from 1/fps be stored without times).
- Bones without a channel keep their node's rest TRS in every key. Rotations are (w, x, y, z), each
  key on the hemisphere of the one before.
- fps: the median key interval h gives the frame numbers n = round(t / h); the rate is
  n_last / t_last (the last key is the most precise estimate, since float32 times carry about 1e-7 of
  their size in error), or 1 / h when the keys are not on such a grid, then rounded to a common rate
  (`COMMON_RATES`: 24, 25, 30, 60, ...) when within 1e-6 of it. `times` is None when the keys are
  exactly 0, 1/fps, 2/fps, ... (to the float32 rounding of the file, 2^-23 of the time).
- Channels of nodes that are not bones (no mesh moves with them) are ignored with one warning per
  file; morph target weights channels likewise (the morph warning).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import DEFAULT_FPS, Animation
from . import _gltfkernels as kernels
from ._gltfaccessors import FLOAT, accessor, floats
from ._gltfdoc import Document, describe
from ._gltfnodes import Nodes
from ._gltfskin import Rig

PATHS = {"translation": 3, "rotation": 4, "scale": 3}
_FLOAT32 = np.dtype("<f4")
_XYZW_TO_WXYZ = np.array([3, 0, 1, 2], dtype=np.int64)
_IN_ORDER = np.arange(4, dtype=np.int64)
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
_INTERPOLATION_SET = frozenset(INTERPOLATIONS)
_TARGET_PATHS = frozenset((*PATHS, "weights"))
CUBIC_TOLERANCE = 1e-6
# Sub-keys per cubic interval at most: a guard against absurd tangents (1e30) asking for billions; the
# tolerance needs up to ~1000 on sparse, strongly curved keys (0.5 s apart, tests), far fewer on dense ones.
MAX_SUBKEYS = 4096
COMMON_RATES = (8.0, 10.0, 12.0, 15.0, 24000 / 1001, 24.0, 25.0, 30000 / 1001, 30.0, 48.0, 50.0,
                60000 / 1001, 60.0, 72.0, 90.0, 96.0, 100.0, 120.0, 144.0, 240.0)  # fmt: skip
RATE_TOLERANCE = 1e-6
FLOAT32_EPS = 2.0**-23
# A scale key within a few float32 steps of 1 is 1: an exporter's rounding, not motion (Blender's
# goblin.glb stores its 28,000 scale keys up to 5 steps, 6e-7, away from 1). They are then not kept,
# which spared its read the largest of its three key arrays and its written file 336 KB of tracks.
UNIT_SCALE = 8 * FLOAT32_EPS
# Keys count as frames of the median interval h when each lies within this fraction of h of one.
GRID_TOLERANCE = 0.1


@dataclass
class Group:
    """The channels of one animation that share a sampler input, an interpolation and a path: decoded
    and evaluated together.

    `raw` holds each track's output as the file stores it (a float32 view of the buffer, mostly),
    made on first use (`tracks`): where the animation's keys are the group's own (the usual case) and
    the tracks lie in one buffer (`words`), the kernel copies them from the buffer straight into the
    Animation's arrays and no view is ever made. `values` (and the cubic tangents), (tracks, keys,
    components) float64 with rotations normalised, are made (`decode`) only where a track must be
    evaluated between its keys. Rotations are in the file's (x, y, z, w) order until they are written
    into the Animation.
    """

    path: str
    interpolation: str
    times: np.ndarray  # (K,)
    bones: np.ndarray  # (m,) the bone each track moves, increasing
    outputs: list[tuple[int, int]]  # (output accessor, sampler) of each track, for messages
    raw: list[np.ndarray | None]  # (K or 3K, c) per track; None until `tracks` makes it from `spans`
    # where the tracks lie in one buffer (buffer, first float32 word, words between keys), None when
    # they are not all plain float32 tracks of one buffer on 4-byte boundaries
    words: tuple[int, np.ndarray, np.ndarray] | None = None
    values: np.ndarray | None = None  # (m, K, c)
    in_tangents: np.ndarray | None = None
    out_tangents: np.ndarray | None = None
    # (buffer, byte offset, byte stride) of each plain float32 track whose view is not made yet
    spans: list[tuple[int, int, int] | None] | None = None

    @property
    def per_key(self) -> int:
        return 3 if self.interpolation == "CUBICSPLINE" else 1

    def tracks(self, doc: Document) -> list[np.ndarray]:
        """`raw`, every track's view made (views of the file's bytes: no copy)."""
        if self.spans is not None:
            count, width = self.per_key * len(self.times), PATHS[self.path]
            for k, span in enumerate(self.spans):  # per track, only where a track is needed as an array
                if span is not None:
                    buffer, start, stride = span
                    self.raw[k] = np.ndarray((count, width), _FLOAT32, doc.buffer(buffer), start, (stride, 4))
            self.spans = None
        return self.raw  # type: ignore[return-value]


def channels(doc: Document, a: int) -> list[Channel]:
    """The channels of animation `a`, read and checked once (both `animated_nodes` and
    `read_animations` use them)."""
    key = ("channels", a)
    cached = doc.derived.get(key)
    if cached is not None:
        return cached
    pointer = f"/animations/{a}"
    with doc.at(pointer):
        anim = doc.item("animations", a)
        samplers = doc.array(anim, pointer, "samplers")
        items = doc.array(anim, pointer, "channels")
        node_count, accessor_count = len(doc.section("nodes")), len(doc.section("accessors"))
        out = _plain_channels(items, samplers, node_count, accessor_count)
        if out is None:
            out = []
            for c, channel in enumerate(items):  # per channel: the common one with the fewest checks
                ch = _plain_channel(channel, samplers, node_count, accessor_count)
                if ch is None:
                    ch = _checked_channel(doc, channel, f"{pointer}/channels/{c}", samplers, pointer)
                out.append(ch)
    doc.derived[key] = out
    return out


def _ints_in(values: list, stop: int) -> bool:
    """Whether every value is an int (not a bool) in 0..stop-1 (one pass in C per test)."""
    return set(map(type, values)) == {int} and min(values) >= 0 and max(values) < stop


def _plain_channels(
    items: list, samplers: list, node_count: int, accessor_count: int
) -> list[Channel] | None:
    """Every channel of an animation, when all are common ones (`_plain_channel`'s), read field by
    field over all channels at once instead of channel by channel; None otherwise (and for none)."""
    if not items or set(map(type, items)) != {dict} or type(samplers) is not list:
        return None
    targets = [c.get("target") for c in items]
    chosen = [c.get("sampler") for c in items]
    if set(map(type, targets)) != {dict} or not _ints_in(chosen, len(samplers)):
        return None
    nodes = [t.get("node") for t in targets]
    paths = [t.get("path") for t in targets]
    if (
        not _ints_in(nodes, node_count)
        or set(map(type, paths)) != {str}
        or not _TARGET_PATHS.issuperset(paths)
    ):
        return None
    used = [samplers[k] for k in chosen]
    if set(map(type, used)) != {dict}:
        return None
    interpolations = [u.get("interpolation", "LINEAR") for u in used]
    inputs = [u.get("input") for u in used]
    outputs = [u.get("output") for u in used]
    if (
        set(map(type, interpolations)) != {str}
        or not _INTERPOLATION_SET.issuperset(interpolations)
        or not _ints_in(inputs, accessor_count)
        or not _ints_in(outputs, accessor_count)
    ):
        return None
    return list(zip(nodes, paths, chosen, interpolations, inputs, outputs, strict=True))


def animated_nodes(doc: Document, count: int) -> np.ndarray:
    """(N,) nodes that a translation, rotation or scale channel of any animation moves."""
    out = np.zeros(count, dtype=bool)
    moved = [
        ch[0]
        for a in range(len(doc.section("animations")))  # per animation and channel
        for ch in channels(doc, a)
        if ch[0] is not None and ch[1] != "weights"
    ]
    out[moved] = True
    return out


def read_animations(doc: Document, nodes: Nodes, rig: Rig | None) -> list[Animation]:
    out = []
    ignored: list[int] = []
    bone_of_node = None if rig is None else rig.bone_of_node.tolist()
    for a in range(len(doc.section("animations"))):  # per animation
        pointer = f"/animations/{a}"
        with doc.at(pointer):
            anim = doc.item("animations", a)
            name = doc.string(anim, pointer, "name", None) or f"animation{a}"
            groups = _groups(doc, a, pointer, bone_of_node, ignored)
            if rig is None:
                continue
            if not groups:
                doc.warn_once(f"empty{a}", "animation %r moves no bone; it is left out", name)
                continue
            out.append(_animation(doc, pointer, name, groups, nodes, rig))
    if ignored:
        doc.warn_once(
            "not-bones",
            "%d animation channel(s) move nodes that no mesh follows (first: node %d); ignored",
            len(ignored),
            ignored[0],
        )
    return out


# A channel as the reader needs it: (node or None, path, sampler index, interpolation, input, output).
Channel = tuple[int | None, str, int, str, int, int]


def _plain_channel(channel: object, samplers: list, node_count: int, accessor_count: int) -> Channel | None:
    """The common channel read with the fewest checks that make it safe; None for anything else, which
    `_checked_channel` reads or explains field by field."""
    if type(channel) is not dict:
        return None
    target, s = channel.get("target"), channel.get("sampler")
    if type(target) is not dict or type(s) is not int or not 0 <= s < len(samplers):
        return None
    node, path, sampler = target.get("node"), target.get("path"), samplers[s]
    if type(sampler) is not dict or type(path) is not str or not (path in PATHS or path == "weights"):
        return None
    if node is not None and (type(node) is not int or not 0 <= node < node_count):
        return None
    interpolation, i, o = sampler.get("interpolation", "LINEAR"), sampler.get("input"), sampler.get("output")
    if (
        type(interpolation) is not str
        or interpolation not in INTERPOLATIONS
        or type(i) is not int
        or type(o) is not int
        or not 0 <= i < accessor_count
        or not 0 <= o < accessor_count
    ):
        return None
    return node, path, s, interpolation, i, o


def _checked_channel(doc: Document, channel: object, cp: str, samplers: list, pointer: str) -> Channel:
    if not isinstance(channel, dict):
        doc.fail(cp, f"expected an object, got {describe(channel)}")
    tp = f"{cp}/target"
    target = doc.object(channel, cp, "target")
    path = doc.string(target, tp, "path")
    if path not in PATHS and path != "weights":
        doc.fail(f"{tp}/path", f"{describe(path)} is not translation, rotation, scale or weights")
    node = doc.ref(target, tp, "node", "nodes", None)
    s = doc.integer(channel, cp, "sampler")
    if s >= len(samplers):
        doc.fail(f"{cp}/sampler", f"sampler {s} does not exist ({pointer} has {len(samplers)})")
    sp = f"{pointer}/samplers/{s}"
    sampler = samplers[s]
    if not isinstance(sampler, dict):
        doc.fail(sp, f"expected an object, got {describe(sampler)}")
    interpolation = doc.string(sampler, sp, "interpolation", "LINEAR")
    if interpolation not in INTERPOLATIONS:
        doc.fail(
            f"{sp}/interpolation", f"{describe(interpolation)} is not one of {', '.join(INTERPOLATIONS)}"
        )
    i = doc.ref(sampler, sp, "input", "accessors")
    o = doc.ref(sampler, sp, "output", "accessors")
    return node, path, s, interpolation, i, o


def _groups(
    doc: Document, a: int, pointer: str, bone_of_node: list[int] | None, ignored: list[int]
) -> list[Group]:
    chosen: dict[tuple[int, str], tuple[int, str, int, int]] = {}
    for c, (node, path, s, interpolation, i, o) in enumerate(channels(doc, a)):  # per channel
        if path == "weights":
            doc.warn_once(
                "morph",
                "morph targets and their weights are ignored (first at %s)",
                f"{pointer}/channels/{c}",
            )
            continue
        if node is None:  # an extension's target (KHR_animation_pointer): nothing of ours
            continue
        bone = -1 if bone_of_node is None else bone_of_node[node]
        if bone < 0:
            ignored.append(node)
            continue
        chosen[bone, path] = (i, interpolation, o, s)  # a second channel of one target: the later wins
    members: dict[tuple[int, str, str], list[tuple[int, int, int]]] = {}
    for (bone, path), (i, interpolation, o, s) in chosen.items():
        members.setdefault((i, interpolation, path), []).append((bone, o, s))
    return [_group(doc, pointer, key, tracks) for key, tracks in members.items()]


def _plain_span(
    doc: Document, acc: object, wanted: str, count: int, element: int, lengths: dict[int, int]
) -> tuple[int, int, int] | None:
    """(buffer, byte offset in it, byte stride) of a plain float32 output accessor of `count`
    elements of `element` bytes, checked as `Document.buffer_view` and `_strided` check them (inside
    its view, the view inside its buffer); None for any other, which the caller reads field by field.
    `lengths`: the byte length of each buffer seen so far."""
    if not (
        type(acc) is dict
        and acc.get("componentType") == FLOAT
        and acc.get("type") == wanted
        and acc.get("count") == count
        and not acc.get("normalized", False)
        and "sparse" not in acc
    ):
        return None
    v, offset = acc.get("bufferView"), acc.get("byteOffset", 0)
    views = doc.section("bufferViews")
    if type(v) is not int or not 0 <= v < len(views) or type(offset) is not int or offset < 0:
        return None
    bv = views[v]
    if type(bv) is not dict:
        return None
    buffer, start, length = bv.get("buffer"), bv.get("byteOffset", 0), bv.get("byteLength")
    stride = bv.get("byteStride")
    if not (
        type(buffer) is int
        and type(start) is int
        and type(length) is int
        and start >= 0
        and length >= 1
        and (stride is None or (type(stride) is int and 4 <= stride <= 252))
    ):
        return None
    size = lengths.get(buffer)
    if size is None:
        if not 0 <= buffer < len(doc.section("buffers")):
            return None
        size = lengths[buffer] = len(doc.buffer(buffer))
    stride = stride or element
    if start + length > size or stride < element or offset + stride * (count - 1) + element > length:
        return None
    return buffer, start + offset, stride


def _group(
    doc: Document, pointer: str, key: tuple[int, str, str], tracks: list[tuple[int, int, int]]
) -> Group:
    input_index, interpolation, path = key
    tracks = sorted(tracks)  # by bone: the bones of a group are then often one slice of the Animation
    first_sp = f"{pointer}/samplers/{tracks[0][2]}"
    times = _times(doc, input_index, f"{first_sp}/input")
    per_key = 3 if interpolation == "CUBICSPLINE" else 1
    wanted = "VEC3" if PATHS[path] == 3 else "VEC4"
    accessors = doc.section("accessors")
    count, width = per_key * len(times), PATHS[path]
    element = 4 * width
    bones = np.array([t[0] for t in tracks], dtype=np.int64)
    outputs = [(o, s) for _, o, s in tracks]
    found = _plain_spans(doc, [accessors[o] for _, o, _ in tracks], wanted, count, element)
    if found is not None:  # the usual group: all its tracks in one buffer, checked at once
        buffer, starts, strides = found
        spans: list[tuple[int, int, int] | None] = [
            (buffer, a, d) for a, d in zip(starts, strides, strict=True)
        ]
        words = None
        if not any([(a | d) & 3 for a, d in zip(starts, strides, strict=True)]):  # on 4-byte boundaries
            words = (buffer, np.array(starts, dtype=np.int64) >> 2, np.array(strides, dtype=np.int64) >> 2)
        return Group(path, interpolation, times, bones, outputs, [None] * len(tracks), words, spans=spans)
    raw: list[np.ndarray | None] = []
    spans = []
    lengths: dict[int, int] = {}
    for _, o, s in tracks:  # per channel: where its keys lie, with the fewest checks
        span = _plain_span(doc, accessors[o], wanted, count, element, lengths)
        if span is None:  # anything else: read or explained field by field
            raw.append(_checked_output(doc, o, f"{pointer}/samplers/{s}/output", wanted, per_key, len(times)))
        else:
            raw.append(None)
        spans.append(span)
    return Group(path, interpolation, times, bones, outputs, raw, None, spans=spans)


def _plain_spans(
    doc: Document, accs: list, wanted: str, count: int, element: int
) -> tuple[int, list[int], list[int]] | None:
    """(buffer, byte offsets, byte strides) of a group's output accessors when every one is a plain
    float32 accessor (`_plain_span`'s checks) and all lie in one buffer, for the kernel; None
    otherwise: the caller then looks at them one by one. No view of the bytes is made and no
    `Document.buffer_view` called per track (what the reader did before: a strided view, a cast and
    checks per track). Measured (2-core machine under load, 2026-12-17, the goblin's 35 rotation
    tracks, best of 7 x 3,000 calls, 4 times): 38-64 us."""
    view_list = doc.section("bufferViews")
    views = len(view_list)
    buffer = None
    size = 0
    low = max(element, 4)
    last = count - 1
    starts, strides = [], []
    for a in accs:  # per track
        if (
            type(a) is not dict
            or a.get("componentType") != FLOAT
            or a.get("type") != wanted
            or a.get("count") != count
            or a.get("normalized", False)
            or "sparse" in a
        ):
            return None
        v, o = a.get("bufferView"), a.get("byteOffset", 0)
        if type(v) is not int or not 0 <= v < views or type(o) is not int or o < 0:
            return None
        bv = view_list[v]
        if type(bv) is not dict:
            return None
        b, s, n, d = (
            bv.get("buffer"),
            bv.get("byteOffset", 0),
            bv.get("byteLength"),
            bv.get("byteStride", element),
        )
        if b != buffer:  # the first track's buffer; any other is left to the caller
            if buffer is not None or type(b) is not int or not 0 <= b < len(doc.section("buffers")):
                return None
            buffer, size = b, len(doc.buffer(b))
        # (in Python, not numpy: a huge number in the file stays a number)
        if (
            type(s) is not int
            or type(n) is not int
            or type(d) is not int
            or s < 0
            or n < 1
            or not low <= d <= 252
            or s + n > size
            or o + d * last + element > n
        ):
            return None
        starts.append(s + o)
        strides.append(d)
    if buffer is None:  # (no track: no group has none)
        return None
    return buffer, starts, strides


def decode(doc: Document, pointer: str, g: Group) -> None:
    """Make `g.values` (and the tangents): float64, finite, rotations of length 1."""
    if g.values is not None:
        return
    raw = g.tracks(doc)
    m, k = len(raw), len(raw[0])
    values = np.concatenate(raw).astype(np.float64).reshape(m, k, -1)
    finite = np.isfinite(values).all(axis=(1, 2))
    if not finite.all():
        _bad_output(doc, pointer, g, int(np.argmax(~finite)), values.reshape(m * k, -1), "not finite")
    if g.per_key == 3:
        g.in_tangents, values, g.out_tangents = values[:, 0::3], values[:, 1::3], values[:, 2::3]
    if g.path == "rotation" and g.per_key == 1:  # a cubic's values are the spline's, as they are
        length = np.sqrt(np.einsum("mkc,mkc->mk", values, values))
        ok = (length > 0).all(axis=1)
        if not ok.all():
            _bad_output(doc, pointer, g, int(np.argmax(~ok)), values, "zero, not a quaternion")
        values = values / length[..., None]
    g.values = np.ascontiguousarray(values)


def _bad_output(doc: Document, pointer: str, g: Group, track: int, values: np.ndarray, what: str) -> None:
    o, s = g.outputs[track]
    rows = np.asarray(g.tracks(doc)[track], dtype=np.float64)
    bad = ~np.isfinite(rows).all(axis=1) if what == "not finite" else ~(np.abs(rows).max(axis=1) > 0)
    key = int(np.argmax(bad))
    doc.fail(
        f"/accessors/{o}",
        f"element {key} is {what} ({rows[key].tolist()}), read as {pointer}/samplers/{s}/output",
    )


def _checked_output(doc: Document, o: int, used_by: str, wanted: str, per_key: int, keys: int) -> np.ndarray:
    acc = accessor(doc, o)
    if acc.type != wanted:
        doc.fail(f"/accessors/{o}/type", f"{acc.type}, but {used_by} needs {wanted}")
    if acc.count != per_key * keys:
        doc.fail(
            used_by,
            f"accessor {o} has {acc.count} elements; {'CUBICSPLINE' if per_key == 3 else 'it'} with"
            f" {keys} keys needs {per_key * keys}",
        )
    return acc.values


def _times(doc: Document, index: int, used_by: str) -> np.ndarray:
    """Key times of an input accessor, one array per accessor (so that the union sees each once)."""
    cached = doc.derived.get(("times", index))
    if cached is not None:
        return cached
    times = floats(doc, index, used_by, ("SCALAR",))[:, 0]
    if len(times) > 1:
        back = np.diff(times) < 0
        if back.any():
            k = int(np.argmax(back)) + 1
            doc.fail(f"/accessors/{index}", f"key times go back at key {k} ({times[k]} after {times[k - 1]})")
    doc.derived[("times", index)] = times
    return times


# --- evaluation --------------------------------------------------------------------------------------


def _subkeys(doc: Document | None, g: Group) -> np.ndarray:
    """Extra key times inside each interval of a cubic group (see the module docstring)."""
    t, v = g.times, g.values
    if len(t) < 2:
        return np.zeros(0)
    td = np.diff(t)[None, :, None]
    v0, v1 = v[:, :-1], v[:, 1:]
    b0 = g.out_tangents[:, :-1] * td
    a1 = g.in_tangents[:, 1:] * td
    c2 = -3.0 * v0 - 2.0 * b0 + 3.0 * v1 - a1
    c3 = 2.0 * v0 + b0 - 2.0 * v1 + a1
    if g.path == "rotation":
        # the played curve is p / |p|: its second derivative, from second differences at 17 points of
        # each interval (x 2 for what they miss); a chord of e between unit quaternions is a turn of
        # about 2e radians, hence the half tolerance
        u = np.linspace(0.0, 1.0, 17)[None, None, :, None]
        p = v0[:, :, None] + b0[:, :, None] * u + c2[:, :, None] * u**2 + c3[:, :, None] * u**3
        q = p / np.maximum(np.linalg.norm(p, axis=-1, keepdims=True), 1e-300)
        second = (q[:, :, :-2] - 2.0 * q[:, :, 1:-1] + q[:, :, 2:]) * 16.0**2
        curvature = 2.0 * np.linalg.norm(second, axis=-1).max(axis=2)
        n = np.ceil(np.sqrt(curvature / (8.0 * 0.5 * CUBIC_TOLERANCE))).max(axis=0)
    else:
        # linear playback between sub-keys h apart (in u) errs by at most h² max|p''| / 8, and |p''| is
        # largest at an end of the interval (p'' is linear in u); relative to the track's size
        curvature = np.maximum(
            np.linalg.norm(2.0 * c2, axis=-1), np.linalg.norm(2.0 * c2 + 6.0 * c3, axis=-1)
        )
        size = np.linalg.norm(v, axis=-1).max(axis=1)
        size = np.where(size > 0, size, np.maximum(curvature.max(axis=1), 1.0))
        n = np.ceil(np.sqrt(curvature / (8.0 * CUBIC_TOLERANCE * size[:, None]))).max(axis=0)
    if doc is not None and (n > MAX_SUBKEYS).any():
        doc.warn_once(
            "subkeys",
            "a cubic spline curves too much to be sampled within %g of its size with %d keys per interval;"
            " it is sampled with %d",
            CUBIC_TOLERANCE,
            MAX_SUBKEYS,
            MAX_SUBKEYS,
        )
    n = np.where(td[0, :, 0] > 0, np.clip(n, 1, MAX_SUBKEYS), 1).astype(np.int64)
    extra = n - 1
    if not extra.any():
        return np.zeros(0)
    k = np.repeat(np.arange(len(n)), extra)
    j = np.arange(int(extra.sum())) - np.repeat(np.cumsum(extra) - extra, extra) + 1
    return t[k] + (t[k + 1] - t[k]) * (j / n[k])


def _jumps(doc: Document, pointer: str, g: Group) -> np.ndarray:
    """Times where the group's values change at once: STEP keys, and input times given twice."""
    t = g.times
    if len(t) < 2:
        return np.zeros(0)
    repeated = t[1:] == t[:-1]
    if g.interpolation != "STEP" and not repeated.any():
        return np.zeros(0)
    decode(doc, pointer, g)
    v = g.values
    differs = (v[:, 1:] != v[:, :-1]).any(axis=(0, 2))
    return t[1:][differs if g.interpolation == "STEP" else differs & repeated]


def slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Exact spherical interpolation of (..., 4) along the shorter arc, u (...,) (no linear shortcut
    for small angles: the stored keys must lie on the arc)."""
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where((dot < 0)[..., None], -q1, q1)
    dot = np.minimum(np.abs(dot), 1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    tiny = sin < 1e-12
    safe = np.where(tiny, 1.0, sin)
    w0 = np.where(tiny, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    w1 = np.where(tiny, u, np.sin(u * theta) / safe)
    q = w0[..., None] * q0 + w1[..., None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def evaluate(g: Group, times: np.ndarray, left: np.ndarray) -> np.ndarray:
    """(m, F, c) values of the group's tracks at `times`; where `left`, the limit from before (a
    jump's first value)."""
    t, v = g.times, g.values
    n = len(t)
    if n == 1:
        return np.broadcast_to(v[:, :1], (v.shape[0], len(times), v.shape[2]))
    if len(times) == n and not left.any() and np.array_equal(times, t):
        return v  # the union is this group's own keys: nothing to interpolate
    k = np.where(left, np.searchsorted(t, times, "left"), np.searchsorted(t, times, "right")) - 1
    kk = np.clip(k, 0, n - 2)
    span = t[kk + 1] - t[kk]
    u = np.clip((times - t[kk]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
    if g.interpolation == "STEP":
        out = v[:, np.clip(k, 0, n - 1)]
    elif g.interpolation == "LINEAR":
        if g.path == "rotation":
            out = slerp(v[:, kk], v[:, kk + 1], np.broadcast_to(u, (v.shape[0], len(u))))
        else:
            w = u[None, :, None]
            out = v[:, kk] * (1.0 - w) + v[:, kk + 1] * w
    else:
        td = span[None, :, None]
        w = u[None, :, None]
        w2, w3 = w * w, w * w * w
        out = (
            (2 * w3 - 3 * w2 + 1) * v[:, kk]
            + (w3 - 2 * w2 + w) * td * g.out_tangents[:, kk]
            + (-2 * w3 + 3 * w2) * v[:, kk + 1]
            + (w3 - w2) * td * g.in_tangents[:, kk + 1]
        )
        if g.path == "rotation":
            length = np.linalg.norm(out, axis=-1, keepdims=True)
            out = np.where(length > 0, out / np.where(length > 0, length, 1.0), v[:, kk])
    before, after = k < 0, k >= n - 1
    if before.any():
        out[:, before] = v[:, :1]
    if after.any():
        out[:, after] = v[:, n - 1 : n]
    return out


def key_grid(doc: Document, pointer: str, groups: list[Group]) -> tuple[np.ndarray, np.ndarray]:
    """(times (F,), left (F,)): the union of the groups' key times (and cubic sub-keys) from 0 on,
    a jump's time twice, its first sample marked `left`."""
    first = groups[0].times
    if (
        all(g.times is first and g.interpolation == "LINEAR" for g in groups)
        and len(first)
        and first[0] >= 0.0
        and (len(first) < 2 or not (first[1:] == first[:-1]).any())
    ):
        # the usual animation: every channel on one input accessor, linear, no time given twice (no
        # jump): the grid is that input (from 0 on), with none of the unions below
        distinct = first if first[0] == 0.0 else np.concatenate([np.zeros(1), first])  # (read-only)
        return distinct, np.zeros(len(distinct), dtype=bool)
    seen: set[int] = set()
    parts = [np.zeros(1)]
    jumps = []
    for g in groups:  # groups sharing one input accessor share its array
        if id(g.times) not in seen:
            seen.add(id(g.times))
            parts.append(g.times)
        if g.interpolation == "CUBICSPLINE":
            decode(doc, pointer, g)
            parts.append(_subkeys(doc, g))
        jumps.append(_jumps(doc, pointer, g))
    distinct = np.unique(np.concatenate(parts))
    distinct = distinct[distinct >= 0.0]
    jump_times = np.unique(np.concatenate(jumps))
    jump_times = jump_times[jump_times > 0.0]
    if not len(jump_times):
        return distinct, np.zeros(len(distinct), dtype=bool)
    twice = np.isin(distinct, jump_times)
    repeats = np.where(twice, 2, 1)
    times = np.repeat(distinct, repeats)
    left = np.zeros(len(times), dtype=bool)
    left[(np.cumsum(repeats) - repeats)[twice]] = True
    return times, left


def frame_rate(times: np.ndarray) -> tuple[float, bool]:
    """(fps, whether the keys are exactly 0, 1/fps, 2/fps, ...), see the module docstring."""
    steps = np.diff(times)
    # the grid's times never decrease: where none repeats, they are their own distinct times
    distinct = times if steps.size and steps.min() > 0.0 else np.unique(times)
    if len(distinct) < 2:
        return DEFAULT_FPS, len(times) <= 1
    if distinct is not times:
        steps = np.diff(distinct)
    steps = np.sort(steps)
    middle = len(steps) // 2  # the median (as np.median takes it, without its overhead)
    h = float(steps[middle] if len(steps) % 2 else (steps[middle - 1] + steps[middle]) / 2)
    worst, apart, last = kernels.grid_fit(np.ascontiguousarray(distinct, dtype=np.float64), h)
    on_grid = worst <= GRID_TOLERANCE * h and apart
    fps = float(last / distinct[-1]) if on_grid and distinct[-1] > 0 else 1.0 / h
    nearest = min(COMMON_RATES, key=lambda r: abs(r - fps))
    if abs(nearest - fps) <= RATE_TOLERANCE * nearest:
        fps = nearest
    even = len(distinct) == len(times) and kernels.on_frames(
        np.ascontiguousarray(times, dtype=np.float64), fps, FLOAT32_EPS
    )
    return fps, even


def _write(out: np.ndarray, bones: np.ndarray, values: np.ndarray, xyzw: bool) -> None:
    """out[:, bones] = values (m, F, c) turned to (F, m, c); quaternions from (x, y, z, w) to
    (w, x, y, z) on the way (no pass of their own)."""
    contiguous = bones[-1] - bones[0] + 1 == len(bones)  # (a group's bones are distinct and sorted)
    columns = slice(int(bones[0]), int(bones[-1]) + 1) if contiguous else bones  # a slice: no fancy index
    turned = values.transpose(1, 0, 2)
    if xyzw:
        out[:, columns, 0] = turned[..., 3]
        out[:, columns, 1:] = turned[..., :3]
    else:
        out[:, columns] = turned


def _write_raw(doc: Document, out: np.ndarray, g: Group, xyzw: bool) -> None:
    """The group's keys as the file stores them, track by track: each float32 column is cast on its
    way into `out`, with no array of its own (fresh memory costs more than the extra calls)."""
    for bone, raw in zip(g.bones.tolist(), g.tracks(doc), strict=True):  # per track
        if xyzw:
            out[:, bone, 0] = raw[:, 3]
            out[:, bone, 1:] = raw[:, :3]
        else:
            out[:, bone] = raw


def _direct(g: Group, times: np.ndarray, left: np.ndarray) -> bool:
    """Whether the kernel copies `g` from the buffer as it is: the grid is the group's own keys and
    its tracks are float32 words of one buffer."""
    return (
        g.words is not None
        and g.per_key == 1
        and g.values is None
        and (g.times is times or (not left.any() and np.array_equal(times, g.times)))
    )


def _keys(doc: Document, pointer: str, name: str, groups: list[Group], rest: np.ndarray, times: np.ndarray,
          left: np.ndarray, out: np.ndarray, fused: bool = False) -> np.ndarray:  # fmt: skip
    """`out` (F, B, c) filled with the keys of one path: rest values where no channel moves the bone.
    `fused` (rotations whose every group the kernel copies): the keys come out normalised, as
    `_normalised` leaves them, and need no pass of it."""
    rotation = name == "rotation"
    fused = fused and rotation
    b = len(rest)
    moved = np.zeros(b, dtype=bool)
    for g in groups:
        moved[g.bones] = True
    if not moved.all():
        still = np.flatnonzero(~moved)
        values = rest[still]  # (finite: the nodes' TRS are checked)
        if fused:  # normalised once as normalise_keys would normalise each key of them (all alike)
            values = values[None].copy()
            kernels.normalise_keys(values)
        out[:, still] = values
    checked = True  # whether every value written is known to be finite
    own_keys = len(times) and not left.any()
    for g in groups:  # per group of channels
        if (fused or not rotation) and _direct(g, times, left):
            buffer, starts, strides = g.words  # type: ignore[misc]
            mode = kernels.ROTATIONS if rotation else kernels.COPY
            bad = kernels.scatter_tracks(doc.words(buffer), starts, strides, g.bones, mode, 0.0, out)
            if bad >= 0:
                track = int(np.searchsorted(g.bones, bad % b))
                finite = np.isfinite(g.tracks(doc)[track]).all()
                _bad_output(doc, pointer, g, track, out, "zero, not a quaternion" if finite else "not finite")
        elif own_keys and g.per_key == 1 and g.values is None and np.array_equal(times, g.times):
            _write_raw(doc, out, g, rotation)
            checked = False
        else:
            decode(doc, pointer, g)
            _write(out, g.bones, evaluate(g, times, left), rotation)
            checked = False
    # (a NaN or inf is the smallest or the largest value)
    if not checked and not (np.isfinite(out.min()) and np.isfinite(out.max())):
        bone = int(np.argmax(~np.isfinite(out).all(axis=(0, 2))))
        g = next(g for g in groups if bone in g.bones)
        _bad_output(doc, pointer, g, int(np.searchsorted(g.bones, bone)), out, "not finite")
    return out


def _unit_scales(doc: Document, groups: list[Group], rest: np.ndarray, times: np.ndarray,
                 left: np.ndarray) -> bool | None:  # fmt: skip
    """Whether every scale key is 1 (within `UNIT_SCALE`), told without making the keys: from the
    file's bytes where the kernel can read every group; None where it cannot (the keys are then made
    and looked at as they are)."""
    moved = np.zeros(len(rest), dtype=bool)
    nothing = np.empty((len(times), len(rest), 0))  # the kernel writes nothing: only the shape is read
    for g in groups:  # per group of scale channels
        if not _direct(g, times, left):
            return None
        buffer, starts, strides = g.words  # type: ignore[misc]
        words = doc.words(buffer)
        if kernels.scatter_tracks(words, starts, strides, g.bones, kernels.UNIT, UNIT_SCALE, nothing) >= 0:
            return False
        moved[g.bones] = True
    return _near_one(rest[~moved])


def _normalised(doc: Document, pointer: str, rotations: np.ndarray, groups: list[Group]) -> np.ndarray:
    """Rotation keys of length 1, each on the hemisphere of the one before (`normalise_keys`)."""
    bad = kernels.normalise_keys(rotations)
    if bad >= 0:
        bone = bad % rotations.shape[1]
        g = next(g for g in groups if bone in g.bones)
        _bad_output(doc, pointer, g, int(np.searchsorted(g.bones, bone)), rotations, "zero, not a quaternion")
    return rotations


def _rest(doc: Document, nodes: Nodes, rig: Rig) -> dict[str, np.ndarray]:
    """The rest TRS of every bone (B, c), once per file: the keys of bones without a channel."""
    cached = doc.derived.get("rest")
    if cached is not None:
        return cached
    bone_nodes = np.array(rig.bone_nodes, dtype=np.int64)
    if (bone_nodes >= 0).all():  # every bone a node (no extra static root): their rest TRS as they are
        rest = {
            "translation": nodes.translations[bone_nodes],
            "rotation": nodes.quaternions[bone_nodes],
            "scale": nodes.scales[bone_nodes],
        }
    else:
        real = bone_nodes >= 0
        b = len(bone_nodes)
        rest = {
            "translation": np.zeros((b, 3)),
            "rotation": np.zeros((b, 4)),
            "scale": np.ones((b, 3)),
        }
        rest["rotation"][:, 0] = 1.0
        rest["translation"][real] = nodes.translations[bone_nodes[real]]
        rest["rotation"][real] = nodes.quaternions[bone_nodes[real]]
        rest["scale"][real] = nodes.scales[bone_nodes[real]]
    doc.derived["rest"] = rest
    return rest


def _animation(
    doc: Document, pointer: str, name: str, groups: list[Group], nodes: Nodes, rig: Rig
) -> Animation:
    times, left = key_grid(doc, pointer, groups)
    f = len(times)
    rest = _rest(doc, nodes, rig)
    b = len(rig.bone_nodes)
    mine = {path: [g for g in groups if g.path == path] for path in PATHS}
    # scale keys that are all 1 are not stored: where the kernel can tell from the file's bytes, they
    # are not made either
    paths = ["translation", "rotation"]
    unit = _unit_scales(doc, mine["scale"], rest["scale"], times, left)
    if not unit:
        paths.append("scale")
    # one block for every key array
    sizes = [f * b * PATHS[p] for p in paths]
    block = np.empty(sum(sizes))
    keys: dict[str, np.ndarray | None] = dict.fromkeys(PATHS)
    start = 0
    fused = all(_direct(g, times, left) for g in mine["rotation"])
    for path, size in zip(paths, sizes, strict=True):  # translation, rotation, scale
        out = block[start : start + size].reshape(f, b, PATHS[path])
        start += size
        keys[path] = _keys(doc, pointer, path, mine[path], rest[path], times, left, out, fused)
    rotations = keys["rotation"]
    if not fused:
        rotations = _normalised(doc, pointer, rotations, mine["rotation"])
    scales = keys["scale"]
    if scales is not None and unit is None and _near_one(scales):  # (False: a key is not 1)
        scales = None
    fps, even = frame_rate(times)
    return Animation(
        name,
        list(rig.skeleton.names),
        rig.skeleton.parents.copy(),
        keys["translation"],
        rotations,
        fps=fps,
        source=doc.path,
        times=None if even else np.array(times),  # (the grid may be an accessor's cached array)
        scales=scales,
    )


def _near_one(values: np.ndarray) -> bool:
    return bool(values.size == 0 or (values.max() <= 1.0 + UNIT_SCALE and values.min() >= 1.0 - UNIT_SCALE))
