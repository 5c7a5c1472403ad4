"""The cloudloop Python module on the shipped sample, checked against the command-line tools.

Needs the built binaries: CLOUDLOOP_BIN_DIR (set by `make test`), else $CARGO_TARGET_DIR/debug
or target/debug of the repository.
"""

import ast
import json
import os
import pathlib
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import cloudloop

ROOT = pathlib.Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "samples" / "mantaflow-steady"
SEED = 7
FRAMES = 60


def bin_dir():
    d = os.environ.get("CLOUDLOOP_BIN_DIR")
    if d is None:
        target = os.environ.get("CARGO_TARGET_DIR", str(ROOT / "target"))
        d = os.path.join(target, "debug")
    d = pathlib.Path(d)
    for name in ("cloudloop-bake", "cloudloop-play"):
        assert (d / name).is_file(), (
            f"{d / name} is missing: build the binaries (cargo build --workspace --bins) or "
            "set CLOUDLOOP_BIN_DIR"
        )
    return d


def cli(name, *args):
    out = subprocess.run(
        [str(bin_dir() / name), *map(str, args)], capture_output=True, text=True
    )
    assert out.returncode == 0, f"{name} {args}: {out.stderr}"
    return out.stdout


@pytest.fixture(scope="session")
def packages(tmp_path_factory):
    d = tmp_path_factory.mktemp("packages")
    made = {}
    for name, opts in {
        "zstd": {},
        "raw": {"codec": "raw"},
        "bits16": {"bits": 16, "codec": "raw"},
        "sky": {"codec": "raw", "skylight": 4},
    }.items():
        out = d / f"{name}.cloudloop"
        made[name] = (out, cloudloop.bake(str(SAMPLE), out, extinction=1.5, **opts))
    return made


@pytest.fixture(scope="session")
def stream_dir(packages, tmp_path_factory):
    """`cloudloop-play stream --out DIR --format npy --trace` of every package."""
    dirs = {}
    for name, (pkg, _) in packages.items():
        d = tmp_path_factory.mktemp(f"stream-{name}")
        cli(
            "cloudloop-play", "stream", pkg, "--frames", FRAMES, "--seed", SEED,
            "--out", d, "--format", "npy", "--trace", d / "trace.jsonl",
        )
        dirs[name] = d
    return dirs


# ----------------------------------------------------------------------------------- bake


def test_bake_has_the_cli_defaults_and_summary(tmp_path):
    py_out = tmp_path / "py.cloudloop"
    cli_out = tmp_path / "cli.cloudloop"
    summary = cloudloop.bake(SAMPLE, py_out)
    cli_summary = json.loads(cli("cloudloop-bake", SAMPLE, "-o", cli_out, "--json"))
    assert summary.keys() == cli_summary.keys()
    for k in ("frames", "dims", "index_origin", "voxel_size", "package_bytes",
              "transitions_kept", "reachable_frames", "sigma"):
        assert summary[k] == cli_summary[k], k
    assert summary["output"] == str(py_out)
    # Deterministic bake, same defaults: the same bytes.
    assert py_out.read_bytes() == cli_out.read_bytes()


def test_bake_options_reach_the_package(packages):
    pkg = cloudloop.open(packages["bits16"][0])
    info = pkg.info
    assert info["extinction"] == 1.5
    assert [c["bits"] for c in info["channels"]] == [16, 16]
    assert info["channels"][0]["codecs"] == [["raw", pkg.frames * info["chunks_per_plane"]]]
    other = pathlib.Path(packages["zstd"][0]).parent / "m3.cloudloop"
    s = cloudloop.bake([SAMPLE], other, interval=3, sun=(0.0, 0.0, 1.0), sigma=0.5)
    info = cloudloop.open(other).info
    assert info["interval"] == 3 and info["sun_direction"] == [0.0, 0.0, 1.0]
    assert info["sigma_factor"] == 0.5 and s["frames"] == info["frames"]
    # attenuation_bits: the attenuation alone in 16 bits (the renderer's octaves need it).
    a16 = pathlib.Path(packages["zstd"][0]).parent / "a16.cloudloop"
    cloudloop.bake(SAMPLE, a16, attenuation_bits=16)
    assert [c["bits"] for c in cloudloop.open(a16).info["channels"]] == [8, 16]


def test_bake_errors_name_the_file(tmp_path):
    with pytest.raises(cloudloop.Error, match="nothing-here"):
        cloudloop.bake(tmp_path / "nothing-here", tmp_path / "x.cloudloop")
    with pytest.raises(cloudloop.Error, match="codec"):
        cloudloop.bake(SAMPLE, tmp_path / "x.cloudloop", codec="lzma")
    with pytest.raises(cloudloop.Error, match="bits"):
        cloudloop.bake(SAMPLE, tmp_path / "x.cloudloop", bits=12)
    first = sorted(SAMPLE.glob("*.vdb"))[0]
    copy = tmp_path / first.name
    shutil.copy(first, copy)
    with pytest.raises(cloudloop.Error, match="also an input"):
        cloudloop.bake([copy, SAMPLE], copy)
    with pytest.raises(TypeError):
        cloudloop.bake(3, tmp_path / "x.cloudloop")
    assert not (tmp_path / "x.cloudloop").exists()


# ------------------------------------------------------------------------------- package


def test_info_is_inspect_json(packages):
    path = packages["zstd"][0]
    pkg = cloudloop.open(path)
    assert pkg.info == json.loads(cli("cloudloop-play", "inspect", path, "--json"))
    assert pkg.frames == pkg.info["frames"]
    assert list(pkg.dims) == pkg.info["dims"]
    assert pkg.path == str(path)


def test_distances_transitions_and_frames_are_exports(packages, tmp_path):
    path = packages["zstd"][0]
    pkg = cloudloop.open(path)
    n = pkg.frames
    cli("cloudloop-play", "export", path, "--distances", tmp_path / "d.npy")
    d = pkg.distances()
    assert d.dtype == np.float64 and d.shape == (n, n)
    np.testing.assert_array_equal(d, np.load(tmp_path / "d.npy"))
    cli("cloudloop-play", "export", path, "--transitions", tmp_path / "t.json")
    assert pkg.transitions() == json.loads((tmp_path / "t.json").read_text())
    nx, ny, nz = pkg.dims
    for i, ch in [(0, "density"), (n - 1, "attenuation"), (n // 2, "density")]:
        cli("cloudloop-play", "export", path, "--frame", i, "--channel", ch,
            "--out", tmp_path / "f.npy")
        f = pkg.frame(i, ch)
        assert f.dtype == np.float32 and f.shape == (nz, ny, nx)
        np.testing.assert_array_equal(f, np.load(tmp_path / "f.npy"))
    np.testing.assert_array_equal(pkg.frame(1), pkg.frame(1, "density"))
    with pytest.raises(cloudloop.Error, match=r"frame 60 does not exist"):
        pkg.frame(n)
    with pytest.raises(cloudloop.Error, match="channel"):
        pkg.frame(0, "skylight")


def test_verify(packages):
    rep = cloudloop.open(packages["raw"][0]).verify()
    assert rep["chunks_checked"] > 0 and rep["bytes_checked"] > 0


# -------------------------------------------------------------------------------- player


@pytest.mark.parametrize("name", ["zstd", "raw", "bits16", "sky"])
def test_player_frames_equal_cloudloop_play_stream(packages, stream_dir, name):
    pkg = cloudloop.open(packages[name][0])
    d = stream_dir[name]
    trace = [json.loads(line) for line in (d / "trace.jsonl").read_text().splitlines()]
    crossfades = 0
    for frame, t in zip(pkg.player(seed=SEED), trace):
        assert (frame.index, frame.a, frame.b) == (t["frame"], t["a"], t["b"])
        assert np.float32(frame.w) == np.float32(t["w"])
        crossfades += frame.b is not None
        l = frame.index
        np.testing.assert_array_equal(frame.density, np.load(d / f"density_{l:06}.npy"))
        np.testing.assert_array_equal(frame.attenuation, np.load(d / f"attenuation_{l:06}.npy"))
        ds, as_ = frame.scales
        np.testing.assert_array_equal(frame.raw_density * np.float32(ds), frame.density)
        np.testing.assert_array_equal(
            frame.raw_attenuation * np.float32(as_), frame.attenuation
        )
        sky = d / f"skylight_{l:06}.npy"
        if name == "sky":
            np.testing.assert_array_equal(frame.skylight, np.load(sky))
            if frame.b is None:
                np.testing.assert_array_equal(frame.skylight, pkg.frame(frame.a, "skylight"))
            assert frame.raw_skylight.dtype == np.uint8
            assert frame.skylight.min() < 0.5 and frame.skylight.max() == 1.0
        else:
            assert frame.skylight is None and frame.raw_skylight is None
            assert not sky.exists()
            with pytest.raises(cloudloop.Error, match="no skylight channel"):
                pkg.frame(0, "skylight")
    assert len(trace) == FRAMES and crossfades > 0


def test_raw_arrays_are_read_only_views_that_outlive_the_step(packages):
    pkg = cloudloop.open(packages["raw"][0])
    nx, ny, nz = pkg.dims
    kept = []
    for frame in zip(range(FRAMES), pkg.player(seed=SEED)):
        f = frame[1]
        raw = f.raw_density
        assert raw.dtype == np.uint8 and raw.shape == (nz, ny, nx)
        assert not raw.flags.writeable
        with pytest.raises(ValueError):
            raw[0, 0, 0] = 1
        # Zero-copy from the map exactly for unblended frames of a raw package.
        assert f.mapped == (f.b is None)
        kept.append((raw, raw.copy(), f.raw_attenuation, f.raw_attenuation.copy()))
    # The player moved on 60 times and the frames are gone: every view still shows its frame.
    for view, copy, aview, acopy in kept:
        np.testing.assert_array_equal(view, copy)
        np.testing.assert_array_equal(aview, acopy)
    wide = next(iter(cloudloop.open(packages["bits16"][0]).player()))
    assert wide.raw_density.dtype == np.uint16 and not wide.raw_attenuation.flags.writeable
    assert not next(iter(cloudloop.open(packages["zstd"][0]).player())).mapped


def test_player_options(packages):
    pkg = cloudloop.open(packages["zstd"][0])
    a = [(f.a, f.b) for _, f in zip(range(80), pkg.player(seed=3, start=10, blend="exact"))]
    b = [(f.a, f.b) for _, f in zip(range(80), pkg.player(seed=3, start=10, threads=1))]
    assert a == b and a[0] == (10, None)
    assert a != [(f.a, f.b) for _, f in zip(range(80), pkg.player(seed=4, start=10))]
    with pytest.raises(cloudloop.Error, match="blend"):
        pkg.player(blend="cubic")


# -------------------------------------------------------------------------------- errors


def test_errors_are_value_errors_naming_the_file(tmp_path):
    missing = tmp_path / "missing.cloudloop"
    with pytest.raises(cloudloop.FileError) as e:
        cloudloop.open(missing)
    assert isinstance(e.value, OSError) and isinstance(e.value, ValueError)
    assert isinstance(e.value, cloudloop.Error) and e.value.errno == 2
    assert str(missing) in str(e.value)
    garbage = tmp_path / "garbage.cloudloop"
    garbage.write_bytes(b"definitely not a package" * 100)
    with pytest.raises(cloudloop.Error, match="garbage.cloudloop") as e:
        cloudloop.open(garbage)
    assert not isinstance(e.value, OSError)
    with pytest.raises(cloudloop.Error, match="mode"):
        cloudloop.open(garbage, mode="stream")
    assert issubclass(cloudloop.Error, ValueError)


def test_corrupt_packages(packages, tmp_path):
    src = packages["raw"][0]
    data = bytearray(src.read_bytes())
    # A flipped byte inside the frame data: opens (the index is intact), verify names it.
    sections = cloudloop.open(src).info["sections"]
    chunk = next(s for s in sections if s["kind"] == "DATA")
    flipped = tmp_path / "flipped.cloudloop"
    data[chunk["offset"] + chunk["length"] // 2] ^= 0xFF
    flipped.write_bytes(data)
    pkg = cloudloop.open(flipped)
    with pytest.raises(cloudloop.Error, match=r"flipped.cloudloop: damaged: 1 place"):
        pkg.verify()
    # Truncated: refused at open with the file named.
    cut = tmp_path / "cut.cloudloop"
    cut.write_bytes(src.read_bytes()[: len(data) // 2])
    with pytest.raises(cloudloop.Error, match="cut.cloudloop"):
        cloudloop.open(cut)
    # Damaged chunk of the first frame: that frame raises, the next one plays.
    first = tmp_path / "first.cloudloop"
    data = bytearray(src.read_bytes())
    data[chunk["offset"]] ^= 0x5A
    first.write_bytes(data)
    player = cloudloop.open(first).player()
    with pytest.raises(cloudloop.Error, match="first.cloudloop: damaged"):
        next(player)
    assert next(player).index == 1


# ---------------------------------------------------------- truncation under a live map


def test_truncated_while_playing_raises_in_map_mode_and_plays_on_in_read_mode(packages, tmp_path):
    for mode in ("map", "read"):
        path = tmp_path / f"{mode}.cloudloop"
        shutil.copy(packages["raw"][0], path)
        player = cloudloop.open(path, mode=mode).player(seed=SEED)
        first = next(player).raw_density.copy()
        with open(path, "r+b") as f:
            f.truncate(4096)
        if mode == "map":
            with pytest.raises(cloudloop.Error, match="changed on disk"):
                next(player)
        else:
            for _ in range(10):
                assert next(player).raw_density.shape == first.shape


def test_a_view_read_after_truncation_is_a_reported_crash_not_a_silent_one(packages, tmp_path):
    path = tmp_path / "victim.cloudloop"
    shutil.copy(packages["raw"][0], path)
    script = textwrap.dedent(
        f"""
        import cloudloop
        frame = next(iter(cloudloop.open({str(path)!r}).player()))
        view = frame.raw_density
        with open({str(path)!r}, "r+b") as f:
            f.truncate(0)
        print(int(view.sum()))
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert out.returncode == -7, (out.returncode, out.stderr)  # SIGBUS
    assert "Fatal Python error: Bus error" in out.stderr, out.stderr
    assert "line 7" in out.stderr, out.stderr  # the traceback points at the read


# --------------------------------------------------------------------------------- stubs


def test_stubs_ship_and_match_the_module():
    pkg_dir = pathlib.Path(cloudloop.__file__).parent
    stub = pkg_dir / "_cloudloop.pyi"
    assert (pkg_dir / "py.typed").is_file() and stub.is_file()
    tree = ast.parse(stub.read_text())
    top = {n.name for n in tree.body if isinstance(n, (ast.ClassDef, ast.FunctionDef))}
    assert top == {"Error", "FileError", "Package", "Player", "Frame", "bake", "open"}
    for cls in (n for n in tree.body if isinstance(n, ast.ClassDef)):
        real = getattr(cloudloop, cls.name)
        for member in cls.body:
            if isinstance(member, ast.FunctionDef):
                assert hasattr(real, member.name), f"{cls.name}.{member.name}"
        public = {m for m in dir(real) if not m.startswith("_")} - set(dir(ValueError)) - set(dir(OSError))
        stubbed = {m.name for m in cls.body if isinstance(m, ast.FunctionDef)}
        assert public <= stubbed, f"{cls.name}: not in the stubs: {public - stubbed}"
