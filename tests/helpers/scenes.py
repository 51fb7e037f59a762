"""Shared test builders (moved out of the test modules, so no test imports another)."""

from __future__ import annotations

TINY_PARK = """
name: tinypark
kind: procedural
camera: {width_px: 3840, height_px: 2160, dfov_deg: 82.0}
fps: 30
sequence_length: 6
n_sequences: 2
allowed_classes: [grass, path, plaza, roof]
procedural:
  world: park
  seed: 3
  extent_m: 200
  texel_m: 0.25
  n_trees: 12
  n_benches: 2
  tree_belt: false
  flight:
    pattern: transect
    start_xy_m: [0, -20]
    heading_deg: 0
    speed_mps: 2.0
    altitude_m: [12, 12]
    gimbal_pitch_deg: [-25, -25]
    yaw_sweep_deg: 0
"""

