"""Frame time of the renderer's draw on this machine's OpenGL (Mesa llvmpipe without a GPU), headless.

    python bench/render.py [BIG_OBJ] [--corpus DIR] [--frames N] [--size 800x600] [--samples 0]

Models: the goblin (Goblin_Reference.smd + Goblin_Anim.smd, GPU-skinned, 35 bones, playing the
animation) and the 898,752-triangle mesh of ../shared/tools/make_bigmesh.py (static; taken from BIG_OBJ,
else $MESHREDUCER_BIGMESH, else generated once into a cache folder).
Per frame and mode it prints:
- frame: wall time of one frame, draw issued and finished (`ctx.finish()`): what the viewer waits for;
- draw call: wall time of `Renderer.draw` returning (moderngl + driver command submission);
- CPU prep: the CPU work outside OpenGL, `Renderer.frame_uniforms` (matrices, bone block packing);
- upload/frame: bytes written to GPU buffers per frame (counted on moderngl.Buffer.write);
- pose: `meshreducer.pose_model`, which the viewer pays per frame too, listed apart.
The side-by-side baseline is the same renderer skinning on the CPU and re-uploading positions and
normals every frame (as the original 2017 program transformed every vertex on the CPU), forced by
setting its bone-block limit to 0.
Times are the best of N frames after 3 warm-up frames (the machine is shared: medians wander).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from _common import SHARED, big_obj

from meshreducer import pose_model

WARMUP = 3


class UploadCounter:
    """Counts bytes written through moderngl.Buffer.write while active."""

    def __init__(self) -> None:
        import moderngl

        self.bytes = 0
        self._cls = moderngl.Buffer
        self._original = moderngl.Buffer.write

    def __enter__(self) -> UploadCounter:
        original = self._original

        def write(buf, data, *args, **kwargs):
            self.bytes += len(memoryview(data).cast("B"))
            return original(buf, data, *args, **kwargs)

        self._cls.write = write
        return self

    def __exit__(self, *exc) -> None:
        self._cls.write = self._original


def measure(ctx, renderer, model, gpu, camera, size, mode, frames, animation) -> dict[str, float]:
    times = {"frame": [], "draw": [], "prep": [], "pose": []}
    duration = animation.duration if animation is not None else 0.0
    with UploadCounter() as uploads:
        for i in range(WARMUP + frames):
            t = (i / 30.0) % duration if duration else 0.0
            t0 = time.perf_counter()
            bones = pose_model(model, animation, t) if animation is not None else None
            t1 = time.perf_counter()
            renderer.clear()
            t2 = time.perf_counter()
            renderer.draw(gpu, camera, size, bone_matrices=bones, mode=mode)
            t3 = time.perf_counter()
            ctx.finish()
            t4 = time.perf_counter()
            renderer.frame_uniforms(gpu, camera, size, bones, None)
            t5 = time.perf_counter()
            if i == WARMUP - 1:
                uploads.bytes = 0
            if i >= WARMUP:
                times["pose"].append(t1 - t0)
                times["draw"].append(t3 - t2)
                times["frame"].append(t4 - t1)
                times["prep"].append(t5 - t4)
        upload_bytes = uploads.bytes / frames
    out = {k: min(v) * 1e3 for k, v in times.items()}
    out["upload"] = upload_bytes
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("obj", nargs="?", help="the 898,752-triangle OBJ (default: see above)")
    parser.add_argument("--corpus", default=str(SHARED / "corpus"))
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--size", default="800x600")
    parser.add_argument("--samples", type=int, default=0, help="MSAA samples (QOpenGLWidget default: 0)")
    args = parser.parse_args()
    size = tuple(int(v) for v in args.size.lower().split("x"))

    import meshreducer
    from meshreducer.render import Camera, Renderer, create_offscreen_context

    ctx = create_offscreen_context()
    print(
        f"OpenGL: {ctx.info['GL_RENDERER']} / {ctx.info['GL_VERSION']}; {size[0]}x{size[1]}, {args.samples}x MSAA"
    )
    samples = min(args.samples, ctx.max_samples)
    fbo = ctx.framebuffer(
        color_attachments=[ctx.renderbuffer(size, 4, samples=samples)],
        depth_attachment=ctx.depth_renderbuffer(size, samples=samples),
    )
    fbo.use()

    goblin = Path(args.corpus) / "source-goblin"
    t = time.perf_counter()
    gob = meshreducer.load(goblin / "Goblin_Reference.smd", animations=[goblin / "Goblin_Anim.smd"])
    print(f"goblin loaded in {time.perf_counter() - t:.2f} s")
    path = big_obj(args.obj)
    t = time.perf_counter()
    big = meshreducer.load(path)
    print(f"{path.name} loaded in {time.perf_counter() - t:.2f} s")

    cases = [
        (
            f"goblin ({gob.mesh.triangle_count:,} tris, {len(gob.skeleton)} bones)",
            gob,
            gob.animations[0],
            args.frames,
        ),
        (f"{path.stem} ({big.mesh.triangle_count:,} tris)", big, None, max(3, args.frames // 4)),
    ]
    header = f"{'model':<38} {'mode':<9} {'skinning':<9} {'frame ms':>9} {'draw ms':>8} {'prep ms':>8} {'pose ms':>8} {'upload B/frame':>15}"
    print(header)
    print("-" * len(header))
    for label, model, animation, frames in cases:
        camera = Camera.frame(*model.mesh.bbox(), up_axis=model.up_axis)
        variants = [("gpu", None)]
        if animation is not None:
            variants.append(("cpu", 0))  # baseline: same renderer, CPU skinning + re-upload each frame
        results = {}
        for skinning, limit in variants:
            renderer = Renderer(ctx)
            if limit is not None:
                renderer.max_capacity = limit
            t = time.perf_counter()
            gpu = renderer.upload(model)
            ctx.finish()
            upload_s = time.perf_counter() - t
            for mode in ("textured", "both"):
                r = measure(ctx, renderer, model, gpu, camera, size, mode, frames, animation)
                results[(skinning, mode)] = r
                print(
                    f"{label:<38} {mode:<9} {skinning:<9} {r['frame']:>9.2f} {r['draw']:>8.3f} {r['prep']:>8.3f}"
                    f" {r['pose']:>8.3f} {r['upload']:>15,.0f}"
                )
            print(f"{'':<38} upload once: {upload_s * 1e3:.1f} ms ({gpu.draw_calls} draw calls per frame)")
            gpu.release()
            renderer.release()
        if ("cpu", "textured") in results:
            for mode in ("textured", "both"):
                ratio = results[("cpu", mode)]["frame"] / results[("gpu", mode)]["frame"]
                print(
                    f"{'':<38} {mode}: GPU skinning frame is {ratio:.2f}x faster than CPU skinning + upload"
                )
    fbo.release()
    ctx.release()


if __name__ == "__main__":
    main()
