"""Loads an exported cloudloop frame (.vdb) into Blender as a volume object and renders it with
Cycles: the check that Blender (3.4) reads what `cloudloop-play stream --format vdb` writes.

usage: blender -b --factory-startup --python blender_render.py -- FRAME.vdb OUT.png [SAMPLES] [WIDTH]

Prints the grids Blender found, the object's world bounding box and, after rendering, the share
of image pixels the cloud changed ("cloud pixels: F"). Exits non-zero on any failure.
"""
import math
import sys

import bpy
from mathutils import Vector


def load_cloud(scene, vdb):
    """Adds the frame `vdb` to `scene` as a volume object; returns (object, volume, lo, hi) with
    the object's world bounding box. Raises when Blender cannot read it or a grid is missing."""
    vol = bpy.data.volumes.new("cloud")
    vol.filepath = vdb
    obj = bpy.data.objects.new("cloud", vol)
    scene.collection.objects.link(obj)
    if not vol.grids.load():
        raise RuntimeError("Blender cannot load %s: %s" % (vdb, vol.grids.error_message))
    names = sorted(g.name for g in vol.grids)
    print("grids:", names)
    for needed in ("density", "sun_transmittance"):
        if needed not in names:
            raise RuntimeError("grid %r missing from %s" % (needed, vdb))
    deps = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(deps)
    corners = [ev.matrix_world @ Vector(c) for c in ev.bound_box]
    lo = Vector([min(c[i] for c in corners) for i in range(3)])
    hi = Vector([max(c[i] for c in corners) for i in range(3)])
    print("world bbox:", tuple(round(v, 6) for v in lo), tuple(round(v, 6) for v in hi))
    if (hi - lo).length <= 0:
        raise RuntimeError("the volume is empty in Blender")
    return obj, vol, lo, hi


def principled_volume(vol, density, color, absorption=None, anisotropy=0.0):
    """A Principled Volume material on `vol` reading its "density" grid: extinction `density`
    per world unit per unit grid value, scattering colour `color` (RGB)."""
    mat = bpy.data.materials.new("cloud")
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    nodes.clear()
    pv = nodes.new("ShaderNodeVolumePrincipled")
    pv.inputs["Density"].default_value = density
    pv.inputs["Color"].default_value = tuple(color) + (1.0,)
    if absorption is not None:
        pv.inputs["Absorption Color"].default_value = tuple(absorption) + (1.0,)
    pv.inputs["Anisotropy"].default_value = anisotropy
    outn = nodes.new("ShaderNodeOutputMaterial")
    mat.node_tree.links.new(pv.outputs["Volume"], outn.inputs["Volume"])
    vol.materials.append(mat)
    return mat


def main():
    argv = sys.argv[sys.argv.index("--") + 1:]
    vdb, out = argv[0], argv[1]
    samples = int(argv[2]) if len(argv) > 2 else 64
    width = int(argv[3]) if len(argv) > 3 else 640
    try:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        scene = bpy.context.scene

        obj, vol, lo, hi = load_cloud(scene, vdb)
        center, size = (lo + hi) / 2, (hi - lo).length

        # Principled Volume reads the "density" grid; density is per world unit.
        principled_volume(vol, 12.0, (0.9, 0.9, 0.92))

        sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
        sun.data.energy = 5.0
        sun.rotation_euler = (math.radians(40), math.radians(20), math.radians(30))
        scene.collection.objects.link(sun)

        world = bpy.data.worlds.new("sky")
        world.use_nodes = True
        world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.25, 0.4, 0.7, 1.0)
        world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.6
        scene.world = world

        cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
        scene.collection.objects.link(cam)
        direction = Vector((1.0, -1.6, 0.55)).normalized()
        cam.location = center + direction * size * 0.95
        cam.rotation_euler = (-direction).to_track_quat("-Z", "Y").to_euler()
        cam.data.lens = 40
        scene.camera = cam

        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = samples
        scene.cycles.use_denoising = False
        scene.render.resolution_x = width
        scene.render.resolution_y = width * 5 // 8
        scene.render.resolution_percentage = 100
        scene.render.image_settings.file_format = "PNG"
        scene.render.filepath = out
        bpy.ops.render.render(write_still=True)

        # How much of the image the cloud changed: render once more without the volume is costly,
        # so compare against the flat sky colour of the image corners instead.
        img = bpy.data.images.load(out)
        px = list(img.pixels)
        w, h = img.size
        def at(x, y):
            i = 4 * (y * w + x)
            return px[i:i + 3]
        sky = at(0, 0)
        changed = 0
        for y in range(0, h, 2):
            for x in range(0, w, 2):
                p = at(x, y)
                if sum(abs(p[i] - sky[i]) for i in range(3)) > 0.05:
                    changed += 1
        frac = changed / ((h // 2) * (w // 2))
        print("cloud pixels: %.4f" % frac)
    except Exception as e:  # report and fail: blender -b --python otherwise exits 0
        print("blender_render.py: error:", e, file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
