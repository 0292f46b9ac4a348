"""Synthetic AVD homes rendered with pybullet's software renderer, in the real AVD on-disk layout.

avd_homes: rooms, furniture, targets, the robot's grid and moves (pure numpy); catalog: the 33
instances, clutter, textures; scene: builds a layout in a pybullet client; avd_render: renders and
writes scans and object images (`avd_render.render_synthetic_avd`, `python -m precompute.synth.avd_render`).
"""
