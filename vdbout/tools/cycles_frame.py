"""Renders one exported cloudloop frame (.vdb) with Blender 3.4 Cycles under a lighting set-up
given as JSON, and writes the linear image as raw little-endian float32 RGB, rows top to
bottom: the reference of `make bench`'s Cycles comparison (bench/src/cycles.rs), which
writes the JSON and reads the image back (no EXR reader needed on the Rust side).

usage: blender -b --factory-startup --python cycles_frame.py -- SETUP.json

SETUP.json keys: vdb, out (the .f32 file), width, height, samples, threads, eye, target, up
(world units), fov_y_deg, sun_direction (world, toward the sun), sun_irradiance (RGB, W/m²:
Cycles' sun strength is irradiance), sky_radiance (RGB, a uniform world background that
lights but is not seen by the camera: the camera sees black), density (Principled Volume
density: extinction per world unit per unit grid value), albedo (RGB: Color, with Absorption
Color black the extinction is `density` and the scattering `density * albedo`), anisotropy
(one Henyey-Greenstein lobe), bounces (volume and total bounces).

Prints "render seconds: S" (bpy.ops.render.render alone, without Blender's start-up and
the file load). Exits non-zero on any failure.
"""
import json
import math
import os
import sys
import time

import bpy
import numpy as np
from mathutils import Vector

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import blender_render  # noqa: E402  (load_cloud, principled_volume)


def main():
    setup = json.load(open(sys.argv[sys.argv.index("--") + 1]))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    _, vol, _, _ = blender_render.load_cloud(scene, setup["vdb"])
    blender_render.principled_volume(
        vol,
        setup["density"],
        setup["albedo"],
        absorption=(0.0, 0.0, 0.0),
        anisotropy=setup["anisotropy"],
    )

    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    e = setup["sun_irradiance"]
    strength = max(e)
    sun.data.energy = strength
    sun.data.color = tuple(c / strength for c in e)
    sun.data.angle = math.radians(0.53)
    # A sun lamp shines along its local -Z: point -Z away from the sun direction.
    to_sun = Vector(setup["sun_direction"]).normalized()
    sun.rotation_euler = to_sun.to_track_quat("Z", "Y").to_euler()
    scene.collection.objects.link(sun)

    world = bpy.data.worlds.new("sky")
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = tuple(setup["sky_radiance"]) + (1.0,)
    bg.inputs["Strength"].default_value = 1.0
    world.cycles_visibility.camera = False
    scene.world = world

    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    scene.collection.objects.link(cam)
    eye, target, up = (Vector(setup[k]) for k in ("eye", "target", "up"))
    cam.location = eye
    forward = (target - eye).normalized()
    cam.rotation_euler = forward.to_track_quat("-Z", "Y").to_euler()
    # to_track_quat("-Z", "Y") keeps world +Z as up, which is what our cameras use.
    if abs(up.normalized().dot(Vector((0.0, 0.0, 1.0))) - 1.0) > 1e-6:
        raise RuntimeError("only up = +z is supported, got %s" % (tuple(up),))
    cam.data.sensor_fit = "VERTICAL"
    cam.data.lens_unit = "FOV"
    cam.data.angle = math.radians(setup["fov_y_deg"])
    scene.camera = cam

    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = setup["samples"]
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.use_denoising = False
    scene.cycles.volume_bounces = setup["bounces"]
    scene.cycles.max_bounces = setup["bounces"]
    scene.cycles.transparent_max_bounces = setup["bounces"]
    scene.cycles.volume_max_steps = 4096
    scene.cycles.seed = 1
    scene.render.threads_mode = "FIXED"
    scene.render.threads = setup["threads"]
    scene.render.resolution_x = setup["width"]
    scene.render.resolution_y = setup["height"]
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    exr = setup["out"] + ".exr"
    scene.render.filepath = exr
    t = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    print("render seconds: %.3f" % (time.perf_counter() - t))

    img = bpy.data.images.load(exr)
    w, h = img.size
    px = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    # Blender's rows go bottom to top; ours top to bottom. Drop alpha.
    rgb = px.reshape(h, w, 4)[::-1, :, :3]
    np.ascontiguousarray(rgb, dtype="<f4").tofile(setup["out"])
    os.remove(exr)
    print("wrote %s (%dx%d linear RGB float32)" % (setup["out"], w, h))


try:
    main()
except Exception as e:  # report and fail: blender -b --python otherwise exits 0
    print("cycles_frame.py: error:", e, file=sys.stderr)
    sys.exit(1)
