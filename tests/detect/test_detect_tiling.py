"""Tile grid, fits-in-tile and the cross-tile merge on literal boxes (no model)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rangebench.detect import TileConfig, fits_in_tile, merge_detections, tile_grid
from rangebench.types import PoseDetections


def test_4k_grid_has_32_tiles_flush_with_the_edges():
    grid = tile_grid(3840, 2160, 640, 128)
    assert len(grid) == 32
    assert all(x1 - x0 == 640 and y1 - y0 == 640 for x0, y0, x1, y1 in grid)
    xs = sorted({g[0] for g in grid})
    ys = sorted({g[1] for g in grid})
    assert xs == [0, 512, 1024, 1536, 2048, 2560, 3072, 3200]
    assert ys == [0, 512, 1024, 1520]
    assert max(g[2] for g in grid) == 3840 and max(g[3] for g in grid) == 2160
    assert grid[0] == (0, 0, 640, 640) and grid[-1] == (3200, 1520, 3840, 2160)


def test_odd_and_small_sizes():
    grid = tile_grid(1001, 777, 640, 128)
    assert [g[:2] for g in grid] == [(0, 0), (361, 0), (0, 137), (361, 137)]
    assert {g[2] for g in grid} == {640, 1001} and {g[3] for g in grid} == {640, 777}
    # A side shorter than a tile gives a tile as long as that side.
    assert tile_grid(500, 300, 640, 128) == [(0, 0, 500, 300)]
    assert tile_grid(1000, 300, 640, 128) == [(0, 0, 640, 300), (360, 0, 1000, 300)]
    with pytest.raises(ValueError):
        tile_grid(100, 100, 64, 64)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 5000), st.integers(1, 3000), st.sampled_from([(640, 128), (320, 64), (512, 0), (100, 36)]))
def test_grid_covers_the_image_and_keeps_the_overlap(w, h, tile):
    tile_px, overlap_px = tile
    grid = tile_grid(w, h, tile_px, overlap_px)
    for x0, y0, x1, y1 in grid:
        assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h
        assert x1 - x0 == min(tile_px, w) and y1 - y0 == min(tile_px, h)
    xs, ys = sorted({g[0] for g in grid}), sorted({g[1] for g in grid})
    assert len(grid) == len(xs) * len(ys)  # a full row-major product
    for starts, length in ((xs, w), (ys, h)):
        assert starts[0] == 0 and min(starts[-1] + tile_px, length) == length  # flush at both edges
        # neighbours overlap by >= overlap_px, hence no gaps either
        assert (np.diff(starts) <= tile_px - overlap_px).all()


def test_fits_in_tile():
    grid = tile_grid(3840, 2160)
    assert fits_in_tile((600, 100, 700, 300), grid)          # inside tile (512..1152)
    assert not fits_in_tile((600, 100, 1200, 300), grid)     # 600 px wide: no 640 tile holds it with that offset
    assert fits_in_tile((3800, 2100, 3840, 2160), grid)      # bottom-right corner
    assert not fits_in_tile((100, 100, 200, 900), grid)      # 800 px tall


def _dets(boxes, scores, sources, kpt_offsets):
    boxes = np.asarray(boxes, float)
    kp = np.stack([np.tile(b[:2], (17, 1)) + o for b, o in zip(boxes, kpt_offsets)])
    return PoseDetections(boxes, np.asarray(scores, float), kp, np.full((len(boxes), 17), 0.9), source=sources)


def test_merge_keeps_the_whole_view_of_a_cut_person():
    # Person at x 600..660 in a 1280x640 frame with tiles (0..640) and (512..1152):
    # tile 0 cuts it at x = 640, tile 1 sees it whole.
    grid = tile_grid(1280, 640, 640, 128)
    assert grid[:2] == [(0, 0, 640, 640), (512, 0, 1152, 640)]
    d = _dets([[600, 100, 640, 280], [600.5, 101, 660, 279]], [0.95, 0.8], ("tile:0", "tile:1"), [1.0, 2.0])
    regions = np.array([grid[0], grid[1]], float)
    m = merge_detections(d, regions, np.ones(2), (1280, 640), TileConfig())
    assert len(m) == 1
    assert m.source == ("tile:0+tile:1",)
    # the whole view (tile 1) wins although its score is lower
    np.testing.assert_allclose(m.xyxy_px[0], [600.5, 101, 660, 279])
    np.testing.assert_allclose(m.kpt_xy_px[0, 0], [602.5, 103])
    assert m.score[0] == pytest.approx(0.8)


def test_merge_keeps_separate_people_and_prefers_tiles_over_the_full_pass():
    cfg = TileConfig()
    regions = np.array([[0, 0, 640, 640], [0, 0, 640, 640], [0, 0, 1280, 640]], float)
    # two people side by side in one tile, plus the full pass seeing the first of them
    d = _dets([[100, 100, 140, 200], [150, 100, 190, 200], [101, 99, 141, 201]], [0.9, 0.9, 0.95],
              ("tile:0", "tile:0", "full"), [0.0, 0.0, 5.0])
    m = merge_detections(d, regions, np.array([1.0, 1.0, 0.5]), (1280, 640), cfg)
    assert len(m) == 2
    src = dict(zip(m.source, m.xyxy_px[:, 0]))
    assert src == {"tile:0+full": 100.0, "tile:0": 150.0}


def test_merge_of_a_person_cut_in_every_tile_takes_the_union_box():
    # 900 px tall person in a 640-tile grid without a full pass: cut by both rows of tiles.
    regions = np.array([[0, 0, 640, 640], [0, 512, 640, 1152]], float)
    d = _dets([[100, 300, 160, 640], [100, 512, 162, 1100]], [0.7, 0.6], ("tile:0", "tile:2"), [0.0, 0.0])
    m = merge_detections(d, regions, np.ones(2), (640, 1152), TileConfig())
    assert len(m) == 1 and m.source == ("tile:0+tile:2",)
    np.testing.assert_allclose(m.xyxy_px[0], [100, 300, 162, 1100])
    # the larger view keeps its keypoints
    np.testing.assert_allclose(m.kpt_xy_px[0, 0], [100, 512])
