"""A third protocol in one file: a ground robot walking past people. Its camera rides at
about head height, so what matters is how far a passer-by is along the ground; it scores
every character like the park protocol (IoU match to the ground truth) but bins it by
its ground range, reports the series ``passer-by`` and keeps detections untracked.

Nothing outside this file knows about it: it registers itself, ``eval`` finds it by the
run manifest's ``protocol: walkby``, and it is forgotten when the tests end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rangebench import protocols
from rangebench.errors import RangebenchError
from rangebench.evaluate.metrics import match_frames
from rangebench.evaluate.pipeline import Scored, Tracked
from rangebench.protocols.park import Park, matched_by_character, park_rows
from tests.helpers.detections import TILES, det_from_gt, store_run_detections
from tests.helpers.evalscene import build_run


class WalkBy(protocols.Protocol):
    name = "walkby"

    def applies_to(self, scene_config) -> bool:
        return getattr(scene_config, "protocol", None) == "walkby"

    def plan(self, scene, cfg, cutouts):
        return Park().plan(scene, cfg, cutouts)  # the robot's clip cut into sequences, characters placed as in park

    def track(self, run, dets_by_frame, stride, cached):
        return Tracked(dets_by_frame, "none")

    def rows(self, run, tracked, frames, iou_min):
        matches = match_frames(run.gt, tracked.dets, frames, iou_min)
        rows = park_rows(run.gt, tracked.dets, matches)
        for r in rows:
            r["distance_m"], r["source"] = r["ground_range_m"], "passer-by"
        return Scored(rows, matched_by_character(run.gt, matches, frames), matches, {})


@pytest.fixture
def walkby():
    protocols.register(WalkBy())
    yield
    protocols.unregister("walkby")


def test_a_third_protocol_is_one_file(walkby, tmp_path):
    from rangebench.evaluate.pipeline import EvalOptions, run_eval

    assert protocols.names() == ["park", "resort", "walkby"]
    run = tmp_path / "walk"
    facts = build_run(run, n_frames=4, protocol="walkby")
    # the near person detected where the ground truth has it, the far one never
    store_run_detections(run, {f: det_from_gt(facts["box"][(f, 1)], facts["kpts"][(f, 1)]) for f in range(4)})
    res = run_eval(EvalOptions(run=run, bins="0,5,10,20,30", tiles=TILES, intent=False, rerun=False, progress=False,
                               n_boot=100), protocols.get)
    assert res["protocol"] == "walkby" and res["tracker"] == "none"
    rows = {r["character_id"]: r for r in json.loads((run / "metrics.json").read_text())["rows"]}
    assert rows[1]["detection_rate"] == 1.0 and rows[2]["detection_rate"] == 0.0
    gt = json.loads((run / "ground_truth.json").read_text())["annotations"]
    for cid in (1, 2):
        ground = np.mean([a["ground_range_m"] for a in gt if a["character_id"] == cid])
        assert rows[cid]["distance_m"] == pytest.approx(ground) and rows[cid]["source"] == "passer-by"
        assert rows[cid]["distance_m"] < facts["distance_m"][cid]  # ground range, not the slant range
    near = next(b for b in res["bins"] if b["bin"] == "5-10")
    assert near["series"] == "passer-by" and near["n_characters"] == 1 and near["detection_rate"] == 1.0


def test_an_unknown_protocol_is_one_clear_error(tmp_path):
    from rangebench.evaluate.pipeline import EvalOptions, run_eval
    from rangebench.runfolder import load_run

    with pytest.raises(RangebenchError, match=r"protocol: expected one of park, resort, got 'robot'"):
        EvalOptions(run=tmp_path, protocol="robot")
    build_run(tmp_path / "r", n_frames=2, protocol="walkby")  # written by a protocol this process does not know
    assert load_run(tmp_path / "r").protocol == "walkby"  # the run folder's reader knows no protocol
    with pytest.raises(RangebenchError, match=r"manifest.json: protocol: expected one of 'park', 'resort', got 'walkby'"):
        run_eval(EvalOptions(run=tmp_path / "r", rerun=False, progress=False), protocols.get)
