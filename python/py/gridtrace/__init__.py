"""gridtrace from Python: render a glTF file to numpy arrays.

    >>> import gridtrace
    >>> out = gridtrace.render("scenes/cornell-box.gltf", width=160, spp=4)
    >>> out["color"].shape, out["color"].dtype
    ((160, 160, 3), dtype('float32'))

The render is the one `gridtrace render` does (the same library call, the same pixels); the
keyword arguments are its flags (docs/cli.md), errors raise :class:`Error` carrying the CLI's
one-line message, and the interpreter is released while the render runs.
"""

import json

import numpy as np

from ._native import Error, frame_path
from ._native import render as _render
from ._native import stitch as _stitch

__all__ = ["Error", "frame_path", "render", "stitch"]
__version__ = "0.1.0"

_AOVS = ("depth", "prim", "visibility")


def render(
    path,
    *,
    backend="cpu",
    camera=None,
    width=None,
    height=None,
    spp=1,
    aovs=_AOVS,
    stats=True,
    progress=None,
    **options,
):
    """Renders the glTF (``.gltf``/``.glb``) file ``path``.

    ``backend`` is ``"cpu"``, ``"gpu"`` (WGSL compute shaders on a Vulkan device) or
    ``"reference"`` (the f64 ground truth). ``camera`` is the scene's camera index, or a dict
    with any of ``eye``, ``target``, ``up`` (3-sequences, world coordinates) and ``fov``
    (vertical, degrees) over the scene's first camera. ``aovs`` names the extra images wanted
    (any of ``"depth"``, ``"prim"``, ``"visibility"``); ``progress(done, total)`` hears the
    pixels finish. Other keywords are the CLI's flags in snake case: ``adapter``, ``seed``,
    ``adaptive``, ``light_samples``, ``max_depth``, ``bounces``, ``glossy_samples``, ``aperture``,
    ``focus_distance``, ``time`` (seconds on the scene's animations' timeline), ``shutter``,
    ``shutter_samples``, ``accel`` (``"auto"``, ``"grid"``, ``"two-level"``), ``packets``,
    ``tile`` (``(i, n)``: strip i of n strips of rows, ``--tile i/n``) and ``output`` (a path:
    also write the image there as ``-o`` does, complete or not at all).

    Returns a dict: ``color`` (height x width x 3 float32, linear RGB, top row first),
    ``depth`` (height x width float32, hit distance, +inf where the ray misses), ``prim``
    (height x width int64, the hit triangle's index, -1 where none), ``visibility`` (height x
    width float32, the lit fraction of the first hit), each where asked for, and ``stats``
    (the ``--stats`` object as a dict) where ``stats`` is true.
    """
    unknown = set(aovs) - set(_AOVS)
    if unknown:
        raise Error(f"unknown AOV(s) {sorted(unknown)} (one of: {', '.join(_AOVS)})")
    index = None
    if isinstance(camera, dict):
        extra = set(camera) - {"eye", "target", "up", "fov"}
        if extra:
            raise Error(f"unknown camera key(s) {sorted(extra)} (one of: eye, target, up, fov)")
        options.update(camera)
    elif camera is not None:
        index = int(camera)
    raw = _render(
        str(path),
        backend=backend,
        camera=index,
        width=width,
        height=height,
        spp=spp,
        aovs=tuple(name in aovs for name in _AOVS),
        stats=stats,
        progress=progress,
        **options,
    )
    h, w = raw["height"], raw["width"]
    out = {"color": np.frombuffer(raw["color"], dtype="<f4").reshape(h, w, 3).copy()}
    for name in _AOVS:
        if name in raw:
            out[name] = np.frombuffer(raw[name], dtype="<f4").reshape(h, w).copy()
    if "prim" in out:
        out["prim"] = out["prim"].astype(np.int64)
    if "stats" in raw:
        out["stats"] = json.loads(raw["stats"])
    return out


def stitch(tiles, output):
    """Stacks the tile files of ``render(..., tile=(i, n), output=...)`` (strips of rows,
    top strip first; all PNG or all PFM, of one width) into the image ``output``, written
    through a temporary file and a rename: ``gridtrace stitch``."""
    _stitch([str(t) for t in tiles], str(output))
