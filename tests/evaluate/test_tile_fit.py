"""``fits_in_tile_fraction`` is computed at eval time against the layout swept, not read
from ground truth: one run evaluated on 640/128 tiles and on 320/64 tiles gives the counts
a hand-written tile list gives, and a stored ``fits_in_tile`` field is ignored."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rangebench import protocols
from tests.helpers.evalscene import H, W, build_run

# The uniform grids on the 640x384 frame, written out by hand (neighbours overlap by at
# least the overlap, the last column / row flush with the edge).
N_FRAMES = 12  # the near person walks (camera slides) across the seam of two 320 tiles
TILES_640 = [(0, 0, 640, 384)]
TILES_320 = [(x, y, x + 320, y + 320) for y in (0, 64) for x in (0, 256, 320)]


def _inside(box, tiles) -> bool:
    return any(box[0] >= a and box[1] >= b and box[2] <= c and box[3] <= d for a, b, c, d in tiles)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("tilefit")
    facts = build_run(root / "run", n_frames=N_FRAMES, near_xy=(0.0, 4.0), move_m=0.1)
    gt = json.loads((root / "run" / "ground_truth.json").read_text())
    for a in gt["annotations"]:
        a["fits_in_tile"] = False  # an old run folder's stored value, wrong for every grid: ignored
    (root / "run" / "ground_truth.json").write_text(json.dumps(gt))
    empty = root / "no_detections.json"
    empty.write_text("[]")
    return root / "run", facts, empty


def _fractions(run_dir: Path, detections: Path, tile_px: int, overlap_px: int) -> dict[int, float]:
    from rangebench.detect import TileConfig
    from rangebench.evaluate.pipeline import EvalOptions, run_eval

    run_eval(EvalOptions(run=run_dir, tiles=TileConfig(tile_px=tile_px, overlap_px=overlap_px),
                         detections_file=detections, rerun=False, intent=False, progress=False, n_boot=20), protocols.get)
    rows = json.loads((run_dir / "metrics.json").read_text())["rows"]
    return {r["character_id"]: r["fits_in_tile_fraction"] for r in rows}


def test_fits_in_tile_follows_the_swept_grid(run):
    run_dir, facts, empty = run
    boxes = {cid: [facts["box"][(f, cid)] for f in range(N_FRAMES)] for cid in (1, 2)}
    want_640 = {cid: sum(_inside(b, TILES_640) for b in bs) / N_FRAMES for cid, bs in boxes.items()}
    want_320 = {cid: sum(_inside(b, TILES_320) for b in bs) / N_FRAMES for cid, bs in boxes.items()}
    assert (W, H) == (640, 384)
    assert want_640 == {1: 1.0, 2: 1.0}
    assert want_320[1] < 1.0 and want_320[2] == 1.0  # the near person is taller than a 320 tile in some frame
    assert _fractions(run_dir, empty, 640, 128) == pytest.approx(want_640)
    assert _fractions(run_dir, empty, 320, 64) == pytest.approx(want_320)


def test_tile_grid_is_the_hand_written_one():
    from rangebench.detect.tiling import tile_grid

    assert tile_grid(W, H, 320, 64) == TILES_320 and tile_grid(W, H, 640, 128) == TILES_640


def test_adaptive_layout_counts_its_own_tiles():
    """With a tiler, each frame's own tiles are used (a box outside every swept tile of
    that frame does not fit)."""
    import numpy as np

    from rangebench.evaluate.tile_fit import swept_tiles, with_fits_in_tile

    class Tiler:
        def layout(self, f):
            return type("L", (), {"tiles": np.array([[0, 0, 100, 100]] if f == 0 else [[0, 0, 640, 384]])})()

    class GT:
        annotations = [{"sequence": 0, "character_id": 7, "bbox": [10, 10, 50, 150]}]

    match = type("M", (), {"ann_idx": np.array([0])})()
    rows = with_fits_in_tile([{"sequence": 0, "character_id": 7}], GT(), {0: match, 1: match},
                             swept_tiles(W, H, None, Tiler()))
    assert rows[0]["fits_in_tile_fraction"] == 0.5
