"""The Python package against the CLI it wraps: the same pixels, the same errors.

Run from the repository root after `maturin build` and `pip install` of the wheel (README,
docs/python.md); `.ci/run` does exactly that. The CLI binary is `target/release/gridtrace`
(or $GRIDTRACE_BIN); under CI=true a missing binary or GPU adapter fails, never skips.
"""

import os
import pathlib
import subprocess
import threading

import numpy as np
import pytest

import gridtrace

ROOT = pathlib.Path(__file__).resolve().parents[2]
CORNELL = ROOT / "scenes" / "cornell-box.gltf"
IN_CI = os.environ.get("CI") == "true"


def cli():
    path = pathlib.Path(os.environ.get("GRIDTRACE_BIN", ROOT / "target" / "release" / "gridtrace"))
    if not path.exists():
        if IN_CI:
            pytest.fail(f"{path} is missing: build it with cargo build --release")
        pytest.skip(f"{path} is missing (build it with cargo build --release)")
    return path


def read_pfm(path):
    """A PFM file as a top-row-first array (height x width x channels, or height x width)."""
    data = pathlib.Path(path).read_bytes()
    tag, size, scale, rest = data.split(b"\n", 3)
    w, h = map(int, size.split())
    assert float(scale) < 0, "little-endian"
    channels = 3 if tag == b"PF" else 1
    values = np.frombuffer(rest, dtype="<f4").reshape(h, w, channels)[::-1]
    return values if channels == 3 else values[:, :, 0]


def test_arrays_have_the_shapes_types_and_meaning_documented():
    out = gridtrace.render(CORNELL, width=48, height=32, spp=2)
    color, depth, prim, vis = out["color"], out["depth"], out["prim"], out["visibility"]
    assert color.shape == (32, 48, 3) and color.dtype == np.float32
    assert depth.shape == prim.shape == vis.shape == (32, 48)
    assert depth.dtype == np.float32 and prim.dtype == np.int64 and vis.dtype == np.float32
    assert np.isfinite(color).all() and (color >= 0).all() and color.max() > 0.1
    # A miss has no triangle and infinite depth, a hit both a triangle and a finite depth.
    assert ((prim == -1) == np.isinf(depth)).all()
    assert (prim >= -1).all() and (prim >= 0).any()
    assert ((vis >= 0) & (vis <= 1)).all()
    stats = out["stats"]
    assert stats["pixels"] == 48 * 32 and stats["backend"] == "cpu"
    assert stats["primary"]["rays"] == 48 * 32 * 3, "the centre ray for the AOVs and two samples"


def test_the_image_and_aovs_are_the_clis_bit_for_bit(tmp_path):
    args = ["--width", "40", "--spp", "3", "--eye", "0.2,1,3.2", "--fov", "50", "--bounces", "1"]
    subprocess.run(
        [cli(), "render", CORNELL, "-o", tmp_path / "c.pfm", "--aov", f"depth={tmp_path / 'd.pfm'}",
         "--aov", f"visibility={tmp_path / 'v.pfm'}", "--aov", f"prim={tmp_path / 'p.pfm'}", "-q", *args],
        check=True,
    )
    out = gridtrace.render(CORNELL, width=40, spp=3, camera={"eye": (0.2, 1, 3.2), "fov": 50}, bounces=1)
    assert np.array_equal(out["color"], read_pfm(tmp_path / "c.pfm"))
    assert np.array_equal(out["depth"], read_pfm(tmp_path / "d.pfm"))
    assert np.array_equal(out["visibility"], read_pfm(tmp_path / "v.pfm"))
    assert np.array_equal(out["prim"], read_pfm(tmp_path / "p.pfm").astype(np.int64))


def gpu_or_skip(**kw):
    try:
        return gridtrace.render(CORNELL, backend="gpu", **kw)
    except gridtrace.Error as e:
        if IN_CI or "adapter" not in str(e).lower():
            raise
        pytest.skip(f"no GPU adapter here: {e}")


def test_gpu_renders_the_cpus_pixels():
    gpu = gpu_or_skip(width=32, spp=2)
    cpu = gridtrace.render(CORNELL, width=32, spp=2)
    assert gpu["stats"]["backend"] == "gpu"
    for name in ("color", "depth", "prim", "visibility"):
        assert np.array_equal(gpu[name], cpu[name]), name


@pytest.mark.parametrize(
    "call, flags",
    [
        (lambda: gridtrace.render(ROOT / "no-such.gltf"), [ROOT / "no-such.gltf"]),
        (lambda: gridtrace.render(CORNELL, width=8, spp=0), [CORNELL, "--width", "8", "--spp", "0"]),
        (lambda: gridtrace.render(CORNELL, width=8, camera=7), [CORNELL, "--width", "8", "--camera", "7"]),
        (lambda: gridtrace.render(CORNELL, width=8, aperture=-1), [CORNELL, "--width", "8", "--aperture=-1"]),
    ],
)
def test_errors_carry_the_clis_one_line_message(call, flags, tmp_path):
    with pytest.raises(gridtrace.Error) as raised:
        call()
    message = str(raised.value)
    assert "\n" not in message and message
    done = subprocess.run([cli(), "render", *flags, "-o", tmp_path / "x.png", "-q"], capture_output=True, text=True)
    assert done.returncode != 0
    assert done.stderr.strip() == f"error: {message}"
    assert not (tmp_path / "x.png").exists()


def test_arguments_the_cli_would_refuse_are_refused_in_one_line():
    for kw in ({"backend": "tpu"}, {"accel": "octree"}, {"aovs": ("depth", "normals")}, {"camera": {"eye": (0, 0, 1), "roll": 3}}):
        with pytest.raises(gridtrace.Error) as raised:
            gridtrace.render(CORNELL, width=8, **kw)
        assert "\n" not in str(raised.value) and "one of" in str(raised.value)


def test_tiles_and_output_files_are_the_clis(tmp_path):
    args = ["--width", "30", "--height", "20", "--spp", "2", "-q"]
    whole = tmp_path / "whole.png"
    subprocess.run([str(cli()), "render", str(CORNELL), "-o", str(whole), *args], check=True)
    tiles = [tmp_path / f"t{i}.png" for i in range(3)]
    for i, tile in enumerate(tiles):
        out = gridtrace.render(CORNELL, width=30, height=20, spp=2, tile=(i, 3), output=tile, stats=False)
        assert out["color"].shape == ((20 * (i + 1)) // 3 - (20 * i) // 3, 30, 3)
    gridtrace.stitch(tiles, tmp_path / "stitched.png")
    assert (tmp_path / "stitched.png").read_bytes() == whole.read_bytes()
    assert str(gridtrace.frame_path("f_###.png", 7)) == "f_007.png"
    for call, message in [
        (lambda: gridtrace.render(CORNELL, width=8, tile=(3, 3)), "must be I/N"),
        (lambda: gridtrace.stitch([tmp_path / "none.png"], tmp_path / "x.png"), "none.png"),
        (lambda: gridtrace.frame_path("f.png", 1), "needs a run of '#'"),
    ]:
        with pytest.raises(gridtrace.Error) as raised:
            call()
        assert message in str(raised.value) and "\n" not in str(raised.value)
    assert not (tmp_path / "x.png").exists()


def test_time_poses_an_animated_scene_as_the_cli_does(tmp_path):
    model = ROOT.parent / "shared" / "models" / "InterpolationTest" / "InterpolationTest.gltf"
    if not model.exists():
        pytest.skip(f"{model} is not present")
    flags = ["--width", "48", "--eye", "0,0,20", "--target", "0,0,0", "--time", "1.25"]
    subprocess.run([cli(), "render", model, "-o", tmp_path / "t.pfm", "-q", *flags], check=True)
    camera = {"eye": (0, 0, 20), "target": (0, 0, 0)}
    posed = gridtrace.render(model, width=48, camera=camera, time=1.25, aovs=())
    assert np.array_equal(posed["color"], read_pfm(tmp_path / "t.pfm"))
    rest = gridtrace.render(model, width=48, camera=camera, aovs=())
    assert not np.array_equal(posed["color"], rest["color"])


def test_camera_index_and_overrides_move_the_view():
    base = gridtrace.render(CORNELL, width=32, aovs=(), stats=False)
    assert set(base) == {"color"}, "no AOVs and no stats where none are asked for"
    moved = gridtrace.render(CORNELL, width=32, camera={"eye": (0.5, 1.0, 2.5), "target": (0, 1, 0)}, aovs=())
    assert not np.array_equal(base["color"], moved["color"])
    first = gridtrace.render(CORNELL, width=32, camera=0, aovs=())
    assert np.array_equal(base["color"], first["color"]), "camera 0 is the default camera"


def test_progress_reaches_the_total_and_its_exceptions_propagate():
    seen = []
    gridtrace.render(CORNELL, width=64, aovs=(), progress=lambda done, total: seen.append((done, total)))
    assert seen and seen[-1][0] == seen[-1][1] == 64 * 64
    assert all(a <= b for (a, _), (b, _) in zip(seen, seen[1:]))

    def fail(done, total):
        raise KeyError("stop")

    with pytest.raises(KeyError):
        gridtrace.render(CORNELL, width=16, aovs=(), progress=fail)


def test_the_interpreter_runs_while_a_render_does():
    ticks = []
    stop = threading.Event()

    def tick():
        while not stop.is_set():
            ticks.append(1)
            stop.wait(0.001)

    t = threading.Thread(target=tick)
    t.start()
    try:
        gridtrace.render(CORNELL, width=160, spp=4, aovs=(), stats=False)
    finally:
        stop.set()
        t.join()
    assert len(ticks) > 5, f"{len(ticks)} ticks: the render held the interpreter"
