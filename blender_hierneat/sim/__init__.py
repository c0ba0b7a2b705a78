"""The simulation core: rig spec, MJCF builder, tasks, networks, evolution, playback.

Never imports bpy: it runs on servers and clusters without Blender.
"""
