"""`simplify()`: check the request, turn it into a triangle target, run one method, keep the model around it."""

from __future__ import annotations

import importlib
import inspect
import logging
import math
import threading
import time
from collections.abc import Callable

from ..errors import SimplifyError
from ..model import Model
from .names import METHODS
from .poses import Poses, pose_matrices, resolve_poses

log = logging.getLogger(__name__)

_MODULES = dict(zip(METHODS, ("quadric", "shortest_edge"), strict=True))  # the module of each simplify_mesh


def target_triangles(count: int, ratio: float | None, triangles: int | None, max_error: float | None) -> int:
    """The triangle count asked for (0 when only `max_error` limits), or SimplifyError."""
    if ratio is not None and triangles is not None:
        raise SimplifyError("give either ratio or triangles, not both")
    if ratio is None and triangles is None and max_error is None:
        raise SimplifyError("give one of ratio, triangles or max_error")
    if max_error is not None and not (
        isinstance(max_error, int | float) and math.isfinite(max_error) and max_error >= 0
    ):
        raise SimplifyError(
            f"max_error must be a finite number >= 0 (a fraction of the bounding-box diagonal), got {max_error!r}"
        )
    if ratio is not None:
        if isinstance(ratio, bool) or not isinstance(ratio, int | float) or not (0.0 < ratio <= 1.0):
            raise SimplifyError(f"ratio must be in (0, 1] (the fraction of triangles kept), got {ratio!r}")
        return max(1, round(ratio * count)) if count else 0
    if triangles is not None:
        if isinstance(triangles, bool) or not isinstance(triangles, int) or triangles < 1:
            raise SimplifyError(f"triangles must be a whole number >= 1, got {triangles!r}")
        if triangles > count:
            raise SimplifyError(f"triangles={triangles} is more than the model has ({count})")
        return triangles
    return 0


def simplify_with_info(
    model: Model,
    *,
    ratio: float | None = None,
    triangles: int | None = None,
    max_error: float | None = None,
    method: str = "quadric",
    seed: int = 0,
    poses: Poses = "auto",
    progress: Callable[[float], None] | None = None,
    cancel: threading.Event | None = None,
    **method_options,
) -> tuple[Model, dict]:
    """Like `simplify`, and also the method's info dict, for summaries (the CLI's "before -> after" line).

    Keys for every method: ``reason`` ("target reached", "max error reached" or "no collapse possible:
    <why>"), ``triangles_in``, ``triangles``, ``target``, ``method``, ``seconds`` and ``error``,
    relative to the bounding-box diagonal: with `max_error`, the Hausdorff distance measured after the
    fact (`metrics.surface_distance`, which the result is held to; ``error_is`` is then "hausdorff"),
    else the method's own estimate (quadric: the largest RMS distance to the planes of a collapse;
    shortest-edge: the longest edge collapsed). Method options (`**method_options`): both methods take
    allow_drop_parts (let separate parts and materials vanish; by default each keeps its simplest
    closed shape); quadric takes uv_weight, normal_weight, border_weight, seam_weight, normalize_cost,
    strategy ("passes" or "heap"), relax_seams and placement ("optimal", "quadric" or "vertex"); shortest-edge
    takes samples. Quadric also gives ``relaxed``: (level, triangles) for each time it loosened the
    seam rules to reach the target (1: seam ends and crossings move; 2: vertices leave seams and cross
    uv islands; 3: material borders move too; the triangles are the input's for a run whose seams were
    free from the start); ``seams_relaxed_at``: the triangles left where the strict seam rules blocked
    the target, else None; ``seams_free_from_start``: whether the result comes from a second run with
    seams free from the start (made where the rules blocked the target or nearly, and kept for being
    nearer the input); ``source_triangles``: for each output triangle, the input triangle it descends
    from; and ``poses``: the (animation name, frame) pairs it weighed.
    """
    if method not in _MODULES:
        raise SimplifyError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    mesh = model.mesh
    target = target_triangles(mesh.triangle_count, ratio, triangles, max_error)
    module = importlib.import_module(f".{_MODULES[method]}", __package__)
    simplify_mesh = module.simplify_mesh
    accepted = {
        name
        for name, p in inspect.signature(simplify_mesh).parameters.items()
        if p.kind == inspect.Parameter.KEYWORD_ONLY
    } - {"max_error_abs", "seed", "progress", "cancel", "pose_matrices"}
    unknown = sorted(set(method_options) - accepted)
    if unknown:
        raise SimplifyError(f"method {method!r} has no option {unknown[0]!r}; it takes {sorted(accepted)}")
    diagonal = mesh.diagonal()
    max_error_abs = None if max_error is None else max_error * (diagonal if diagonal > 0 else 1.0)
    if mesh.triangle_count == 0:
        info = {
            "reason": "no collapse possible: the mesh has no triangles",
            "triangles": 0,
            "triangles_in": 0,
        }
        info.update(target=0, method=method, error=0.0, seconds=0.0)
        return model.with_mesh(mesh.copy()), info
    started = time.perf_counter()
    chosen = resolve_poses(model, poses)
    if chosen and "pose_matrices" in inspect.signature(simplify_mesh).parameters:
        method_options["pose_matrices"] = pose_matrices(model, chosen)
    elif chosen:
        if not isinstance(poses, str):
            log.warning("method %r does not weigh animation poses; it uses the bind pose only", method)
        chosen = []
    new_mesh, info = simplify_mesh(
        mesh,
        target,
        max_error_abs=max_error_abs,
        seed=seed,
        progress=progress,
        cancel=cancel,
        **method_options,
    )
    info = dict(info)
    reason = str(info.get("reason", ""))
    if reason != "target reached" and not (target == 0 and "max error" in reason):
        log.warning(
            "simplification stopped at %d triangles (target %d): %s", new_mesh.triangle_count, target, reason
        )
    info.setdefault("seconds", time.perf_counter() - started)
    info.setdefault("triangles", new_mesh.triangle_count)
    info["triangles_in"] = mesh.triangle_count
    info["target"] = target
    info["method"] = method
    info["poses"] = [(a.name, f) for a, f in chosen]
    if "error" in info and diagonal > 0:
        info["error"] = float(info["error"]) / diagonal
    return model.with_mesh(new_mesh), info


def simplify(
    model: Model,
    *,
    ratio: float | None = None,
    triangles: int | None = None,
    max_error: float | None = None,
    method: str = "quadric",
    seed: int = 0,
    poses: Poses = "auto",
    progress: Callable[[float], None] | None = None,
    cancel: threading.Event | None = None,
    **method_options,
) -> Model:
    """A model with fewer triangles and the same materials, skeleton and animations.

    Exactly one of `ratio` (fraction of triangles kept, in (0, 1]) and `triangles` (the count), or
    `max_error` (relative to the bounding-box diagonal) alone or with one of them. The target is met to
    within 2 triangles unless topology forbids it; then a warning says why. Deterministic for a seed.
    `progress(fraction)` is called with rising values 0..1; setting `cancel` raises `Cancelled`.

    `poses`: the animation poses whose error the quadric method weighs besides the bind pose's:
    "auto" (frames that cover the motion of all the model's animations; nothing without animations),
    a list of (animation, frame), or None for the bind pose alone.
    """
    result, _ = simplify_with_info(
        model,
        ratio=ratio,
        triangles=triangles,
        max_error=max_error,
        method=method,
        seed=seed,
        poses=poses,
        progress=progress,
        cancel=cancel,
        **method_options,
    )
    return result


def seams_said(facts: dict) -> str:
    """What a summary says of the uv seams and material borders where the engine let them move (a
    texture may then slide along them), from `simplify_with_info`'s facts (``seams_relaxed_at``,
    ``seams_free_from_start``, ``relaxed``, as they are or read back from JSON); "" where they held."""
    blocked = facts.get("seams_relaxed_at")
    if facts.get("seams_free_from_start"):
        why = f"held, they stop the reduction at {blocked:,} triangles" if blocked else "nearer the input so"
        said = f"uv seams free from the start ({why})"
    elif blocked is not None:
        said = f"uv seams held down to {blocked:,} triangles, then moved"
    else:
        return ""
    borders = [t for level, t in facts.get("relaxed", []) if level >= 3]
    if borders:
        said += f", material borders from {borders[0]:,} triangles on"
    return said + ": the texture may slide along them"


def seam_facts(info: dict) -> dict:
    """The keys of `simplify_with_info`'s facts that say where the uv seams and material borders moved,
    as JSON takes them (what `seams_said` reads back from a saved record): none for a method without
    seam rules."""
    if "seams_free_from_start" not in info:
        return {}
    at = info.get("seams_relaxed_at")
    return {
        "seams_relaxed_at": None if at is None else int(at),
        "seams_free_from_start": bool(info["seams_free_from_start"]),
        "relaxed": [[int(level), int(t)] for level, t in info.get("relaxed", [])],
    }
