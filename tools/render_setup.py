"""Scene setup shared by the headless figure renders (tools/render_*.py, make_user_guide_figures.py):
a camera looking along a direction, one sun, a plain world, Cycles on the CPU."""
import bpy
import numpy as np


def aim_camera(scene, cam, location, direction):
    """Place ``cam`` at ``location`` looking along ``direction`` (y up in the image) and make it the
    scene camera."""
    from mathutils import Vector
    cam.location = tuple(location)
    cam.rotation_euler = Vector(tuple(np.asarray(direction, dtype=float))).to_track_quat('-Z', 'Y').to_euler()
    scene.camera = cam


def light_and_render(scene, *, sun_energy, sun_rotation, world_color, world_strength, samples, resolution):
    """One sun, a uniform world background, Cycles CPU without denoising at ``resolution`` (x, y),
    Standard view transform, opaque film."""
    sun_data = bpy.data.lights.new("sun", 'SUN')
    sun_data.energy = sun_energy
    sun = bpy.data.objects.new("sun", sun_data)
    sun.rotation_euler = sun_rotation
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("w")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (*world_color, 1)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = world_strength
    scene.world = world
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.film_transparent = False
    scene.view_settings.view_transform = 'Standard'
