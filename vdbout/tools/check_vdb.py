"""Checks an exported cloudloop .vdb frame with the reference implementation (pyopenvdb).

usage: /usr/bin/python3 check_vdb.py FILE.vdb SPEC_JSON

SPEC_JSON: {"dims": [nx, ny, nz], "origin": [ox, oy, oz], "density": PATH, "transmittance": PATH,
            "sky": PATH (optional: the sky_visibility grid),
            "index_to_world": 4x4 row-major world = M (i, j, k, 1) of the grid's index, "half": bool}
PATH: a .npy of shape (nz, ny, nx) or raw little-endian float32 in that order.
Checks grid names, class, backgrounds, half flag, active voxel count and topology (density > 0),
active bbox, the file_* metadata, voxel size and translation, and every voxel value.
Prints "ok: ..." and exits 0, or raises (exit 1).
"""
import json
import sys

import numpy as np
import pyopenvdb as vdb

path, spec = sys.argv[1], json.loads(sys.argv[2])
nx, ny, nz = spec["dims"]
origin = np.array(spec["origin"])


def load(p):
    if p.endswith(".npy"):
        a = np.load(p)
    else:
        a = np.fromfile(p, "<f4").reshape(nz, ny, nx)
    assert a.shape == (nz, ny, nx), (p, a.shape)
    return a.astype(np.float32).transpose(2, 1, 0)  # -> [x, y, z]


D, T = load(spec["density"]), load(spec["transmittance"])
S = load(spec["sky"]) if spec.get("sky") else None
active = D > 0
count = int(active.sum())
grids, _ = vdb.readAll(path)
names = sorted(g.name for g in grids)
want_names = ["density", "sun_transmittance"] + (["sky_visibility"] if S is not None else [])
assert names == sorted(want_names), names
idx = np.argwhere(active)
for g in grids:
    dens = g.name == "density"
    bg = 0.0 if dens else 1.0
    assert g.gridClass == "fog volume", g.gridClass
    assert g.background == bg, (g.name, g.background)
    assert g.saveFloatAsHalf == spec["half"], g.saveFloatAsHalf
    assert g.activeVoxelCount() == count, (g.name, g.activeVoxelCount(), count)
    meta = g.metadata
    assert meta["file_voxel_count"] == count, meta
    if count:
        lo = tuple(int(v) for v in idx.min(axis=0) + origin)
        hi = tuple(int(v) for v in idx.max(axis=0) + origin)
        assert g.evalActiveVoxelBoundingBox() == (lo, hi), (g.evalActiveVoxelBoundingBox(), lo, hi)
        assert tuple(meta["file_bbox_min"]) == lo and tuple(meta["file_bbox_max"]) == hi, meta
    m = np.array(spec["index_to_world"], float)
    for ijk in [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (-3, 5, 7)]:
        w = g.transform.indexToWorld(ijk)
        assert np.allclose(w, m[:3, :3] @ np.array(ijk, float) + m[:3, 3], rtol=1e-12, atol=1e-12), (ijk, w)
    vs = g.transform.voxelSize()
    assert np.allclose(vs, np.linalg.norm(m[:3, :3], axis=0), rtol=1e-9), vs
    # Active topology, voxel by voxel.
    on = np.zeros(D.shape, bool)
    for item in g.citerOnValues():
        assert item["count"] == 1, "unexpected active tile"
        p = np.array(item["min"]) - origin
        assert (p >= 0).all() and (p < [nx, ny, nz]).all(), ("active voxel outside the frame", p)
        on[tuple(p)] = True
    assert (on == active).all(), "active topology differs from density > 0"
    # Every value (inactive voxels read as the background).
    got = np.zeros(D.shape, np.float32)
    got.fill(-7.0)
    g.copyToArray(got, ijk=tuple(int(v) for v in origin))
    other = S if g.name == "sky_visibility" else T
    want = D if dens else np.where(active, other, np.float32(1.0))
    if spec["half"]:
        want = want.astype(np.float16).astype(np.float32)
    bad = np.argwhere(got != want)
    assert len(bad) == 0, (g.name, len(bad), bad[:3], got[tuple(bad[0])], want[tuple(bad[0])])
print("ok: %s: %d grids, %d active voxels" % (path, len(grids), count))
