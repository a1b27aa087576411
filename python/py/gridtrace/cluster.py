"""Frames and tiles across machines, on Dask (``dask.distributed``).

Each frame of an animation and each tile (strip of rows) of a large image is one Dask task
that renders through :func:`gridtrace.render` in the worker's own process and writes its file
through a temporary name and a rename. A task is therefore idempotent: run twice, it writes
the same bytes; killed mid-frame (its worker dies, the scheduler runs it again elsewhere), it
leaves no partial file. Workers must see the scene and the output directory at the same paths
(one machine, or a shared file system)::

    from dask.distributed import Client
    from gridtrace import cluster

    client = Client("tcp://scheduler:8786")        # or Client(LocalCluster(...))
    cluster.render_frames(client, "anim.gltf", range(0, 240), "out/frame_####.png",
                          fps=24, width=1920, height=1080, spp=64)
    cluster.render_tiles(client, "city.glb", 32, "poster.png", width=16384, height=8192)

Settings are :func:`gridtrace.render`'s keywords. The images are byte for byte what
``gridtrace render --frames`` and ``gridtrace render --tile`` then ``gridtrace stitch`` write.
"""

import os
import uuid

import numpy as np

import gridtrace

__all__ = ["render_frames", "render_tiles"]


def _frame_task(scene, time, target, settings, skip_existing):
    if skip_existing and os.path.exists(target):
        return target
    gridtrace.render(scene, time=time, output=target, aovs=(), stats=False, **settings)
    return target


def _tile_task(scene, index, count, target, settings):
    gridtrace.render(scene, tile=(index, count), output=target, aovs=(), stats=False, **settings)
    return target


def _tag():
    return uuid.uuid4().hex[:8]


def render_frames(client, scene, frames, output, *, fps=24.0, retries=2, skip_existing=False, **settings):
    """Renders frames ``frames`` (an iterable of frame numbers) of ``scene``'s animations, one
    task per frame: frame ``f`` is the scene posed at ``f / fps`` seconds (in float32, as the
    CLI's ``--fps``), written to ``output`` with the frame number in place of its last run of
    ``#`` (``frame_####.png``). ``retries``: how often a task that raised is run again (a task
    whose worker died is rescheduled by Dask itself). ``skip_existing``: leave frames whose file
    exists (resuming a sequence). Returns the files, in frame order."""
    # The CLI's time: f64(frame) / f64(f32 fps), rounded to f32.
    fps32 = float(np.float32(fps))
    if not fps32 > 0 or not np.isfinite(fps32):
        raise gridtrace.Error(f"--fps {fps} must be a positive number")
    frames = list(frames)
    targets = [str(gridtrace.frame_path(str(output), f)) for f in frames]
    tag = _tag()
    futures = [
        client.submit(
            _frame_task,
            str(scene),
            float(np.float32(f / fps32)),
            target,
            dict(settings),
            skip_existing,
            key=f"gridtrace-frame-{f}-{tag}",
            retries=retries,
        )
        for f, target in zip(frames, targets)
    ]
    return client.gather(futures)


def render_tiles(client, scene, tiles, output, *, retries=2, **settings):
    """Renders ``scene`` as ``tiles`` strips of rows, one task per strip (``--tile i/n``), each
    written beside ``output`` as ``<output stem>.tile-IIII-of-NNNN<ext>``, then stitches them
    into ``output`` (PNG or PFM) and removes them. Returns ``output``."""
    root, ext = os.path.splitext(str(output))
    targets = [f"{root}.tile-{i:04}-of-{tiles:04}{ext}" for i in range(tiles)]
    tag = _tag()
    futures = [
        client.submit(_tile_task, str(scene), i, tiles, target, dict(settings), key=f"gridtrace-tile-{i}-{tag}", retries=retries)
        for i, target in enumerate(targets)
    ]
    client.gather(futures)
    gridtrace.stitch(targets, output)
    for target in targets:
        os.remove(target)
    return str(output)
