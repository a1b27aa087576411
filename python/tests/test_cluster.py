"""Frames and tiles on a local Dask cluster (`gridtrace.cluster`): two worker processes on this
machine, each task a frame or a tile rendered in the worker's own process. The files are the
CLI's byte for byte (`--frames`, `--tile` then `stitch`), and a worker killed mid-frame has its
task run again with every frame still right and no partial file left.

`python/test.sh` installs dask and distributed; under CI=true their absence fails the tests.
"""

import base64
import json
import os
import pathlib
import signal
import struct
import subprocess
import sys
import threading
import time

import pytest

import gridtrace

from test_render import CORNELL, IN_CI, cli

try:
    import cloudpickle
    from dask.distributed import Client, LocalCluster

    from gridtrace import cluster
except ImportError as e:  # pragma: no cover - the environment decides
    if IN_CI:
        raise
    pytest.skip(f"dask.distributed is not installed ({e})", allow_module_level=True)

# The helpers below run on the workers (client.run), which cannot import this test module.
cloudpickle.register_pickle_by_value(sys.modules[__name__])

VIEW = {"camera": {"eye": (1.5, 0, 6), "target": (1.5, 0, 0), "fov": 40}, "seed": 7}
VIEW_FLAGS = ["--eye", "1.5,0,6", "--target", "1.5,0,0", "--fov", "40", "--seed", "7", "-q"]


def moving_square(folder):
    """An emissive square, [-0.5, 0.5]^2 at z = 0, translated LINEAR from x = 0 at 0 s to x = 3
    at 1 s (tests/common's `moving_square`)."""

    def floats(values):
        return struct.pack(f"<{len(values)}f", *values)

    corners = [-0.5, -0.5, 0, 0.5, -0.5, 0, 0.5, 0.5, 0, -0.5, -0.5, 0, 0.5, 0.5, 0, -0.5, 0.5, 0]
    views, blob = [], b""
    for part in [floats(corners), floats([0.0, 1.0]), floats([0, 0, 0, 3, 0, 0])]:
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(part)})
        blob += part
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "material": 0}]}],
        "materials": [
            {"pbrMetallicRoughness": {"baseColorFactor": [0, 0, 0, 1], "metallicFactor": 0}, "emissiveFactor": [1, 1, 1]}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 6, "type": "VEC3", "min": [-0.5, -0.5, 0], "max": [0.5, 0.5, 0]},
            {"bufferView": 1, "componentType": 5126, "count": 2, "type": "SCALAR", "min": [0], "max": [1]},
            {"bufferView": 2, "componentType": 5126, "count": 2, "type": "VEC3"},
        ],
        "animations": [
            {
                "channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}],
                "samplers": [{"input": 1, "output": 2, "interpolation": "LINEAR"}],
            }
        ],
        "bufferViews": views,
        "buffers": [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode()}],
    }
    path = pathlib.Path(folder) / "moving-square.gltf"
    path.write_text(json.dumps(doc))
    return path


def run_cli(*args):
    out = subprocess.run([str(cli()), *map(str, args)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out


@pytest.fixture(scope="module")
def client():
    local = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    c = Client(local)
    yield c
    c.close()
    local.close()


def leftovers(folder):
    """Hidden temporary files of the staged writes (`.NAME.PID.tmp`)."""
    return [p.name for p in pathlib.Path(folder).iterdir() if p.name.startswith(".")]


def test_frames_on_the_cluster_are_the_clis_frames(tmp_path, client):
    scene = moving_square(tmp_path)
    files = cluster.render_frames(client, scene, range(0, 6), tmp_path / "dask_##.png", fps=5, width=96, height=32, spp=4, **VIEW)
    assert [pathlib.Path(f).name for f in files] == [f"dask_{f:02}.png" for f in range(6)]
    run_cli("render", scene, "-o", tmp_path / "cli_##.png", "--frames", "0..5", "--fps", "5",
            "--width", "96", "--height", "32", "--spp", "4", *VIEW_FLAGS)
    for f in range(6):
        assert (tmp_path / f"dask_{f:02}.png").read_bytes() == (tmp_path / f"cli_{f:02}.png").read_bytes(), f
    # The square moves: the frames differ.
    assert (tmp_path / "dask_00.png").read_bytes() != (tmp_path / "dask_05.png").read_bytes()
    assert leftovers(tmp_path) == []


def test_tiles_on_the_cluster_stitch_to_the_whole_render(tmp_path, client):
    out = cluster.render_tiles(client, CORNELL, 4, tmp_path / "poster.png", width=64, height=50, spp=2, bounces=1)
    run_cli("render", CORNELL, "-o", tmp_path / "whole.png", "--width", "64", "--height", "50", "--spp", "2", "--bounces", "1", "-q")
    assert pathlib.Path(out).read_bytes() == (tmp_path / "whole.png").read_bytes()
    # The tiles are gone, and nothing half-written is left.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["poster.png", "whole.png"]


def executing(dask_worker):
    """The keys a worker is running now, and its process id."""
    return os.getpid(), [str(ts.key) for ts in dask_worker.state.executing]


def test_a_worker_killed_mid_frame_is_retried_and_every_frame_is_right(tmp_path, client):
    scene = moving_square(tmp_path)
    # About a second a frame on this machine's cores, so the kill lands inside a render.
    settings = dict(width=320, height=80, spp=1024, **VIEW)
    frames = range(0, 4)
    pattern = tmp_path / "f_##.png"
    result = {}
    thread = threading.Thread(
        target=lambda: result.update(files=cluster.render_frames(client, scene, frames, pattern, fps=5, **settings))
    )
    before = {pid for pid, _ in client.run(executing).values()}
    thread.start()
    killed = None
    deadline = time.time() + 60
    while killed is None and time.time() < deadline:
        for pid, keys in client.run(executing).values():
            frame_keys = [k for k in keys if k.startswith("gridtrace-frame-")]
            if frame_keys:
                frame = int(frame_keys[0].split("-")[2])
                time.sleep(0.2)
                # Still rendering: its file is not there yet.
                if not (tmp_path / f"f_{frame:02}.png").exists():
                    os.kill(pid, signal.SIGKILL)
                    killed = (pid, frame)
                break
        time.sleep(0.05)
    assert killed is not None, "no frame was seen rendering"
    thread.join(timeout=180)
    assert not thread.is_alive() and "files" in result, "the frames did not all finish"
    # The killed worker was replaced by a new process.
    after = {pid for pid, _ in client.run(executing).values()}
    assert killed[0] in before and killed[0] not in after
    run_cli("render", scene, "-o", tmp_path / "cli_##.png", "--frames", "0..3", "--fps", "5",
            "--width", "320", "--height", "80", "--spp", "1024", *VIEW_FLAGS)
    for f in frames:
        assert (tmp_path / f"f_{f:02}.png").read_bytes() == (tmp_path / f"cli_{f:02}.png").read_bytes(), f
    print(f"killed worker pid {killed[0]} while it rendered frame {killed[1]}; the frame was rendered again")
    # A killed render can leave only its hidden temporary file, never a partial frame; the
    # staged write happens after the render, so here there is none.
    assert leftovers(tmp_path) == []
