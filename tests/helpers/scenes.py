"""Scene YAMLs the tests write: one builder for the small procedural Park scenes."""

from __future__ import annotations


def park_scene_yaml(name: str, *, seed: int, sequence_length: int, n_sequences: int, dfov_deg: float = 82.0,
                    extent_m: int = 200, texel_m: float = 0.25, n_trees: int = 12, n_benches: int = 2,
                    start_xy_m: tuple[int, int] = (0, -20), speed_mps: float = 2.0, altitude_m: int = 12,
                    pitch_deg: int = -25, extra: str = "") -> str:
    """A procedural Park scene flown as a straight transect at a fixed altitude and gimbal pitch
    (``extra``: more lines under ``procedural:``, indented two spaces)."""
    return f"""
name: {name}
kind: procedural
camera: {{width_px: 3840, height_px: 2160, dfov_deg: {dfov_deg}}}
fps: 30
sequence_length: {sequence_length}
n_sequences: {n_sequences}
allowed_classes: [grass, path, plaza, roof]
procedural:
  world: park
  seed: {seed}
  extent_m: {extent_m}
  texel_m: {texel_m}
  n_trees: {n_trees}
  n_benches: {n_benches}
  tree_belt: false
  flight:
    pattern: transect
    start_xy_m: [{start_xy_m[0]}, {start_xy_m[1]}]
    heading_deg: 0
    speed_mps: {speed_mps}
    altitude_m: [{altitude_m}, {altitude_m}]
    gimbal_pitch_deg: [{pitch_deg}, {pitch_deg}]
    yaw_sweep_deg: 0
{extra}"""


TINY_PARK = park_scene_yaml("tinypark", seed=3, sequence_length=6, n_sequences=2)
