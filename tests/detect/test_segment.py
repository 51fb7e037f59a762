import numpy as np
import pytest

from rangebench.detect.backend import default_weights
from rangebench.detect.segment import SegmentationModel
from rangebench.errors import RangebenchError


@pytest.fixture(scope="module")
def untrained_seg_pt(tmp_path_factory):
    """A real ultralytics segmentation checkpoint built offline from its architecture
    yaml (untrained weights: it loads and runs like any user-supplied *-seg.pt)."""
    from ultralytics import YOLO

    path = tmp_path_factory.mktemp("seg") / "tiny-seg.pt"
    YOLO("yolo11n-seg.yaml").save(str(path))
    return path


def test_loads_a_segmentation_model_and_returns_masks_at_image_size(untrained_seg_pt):
    m = SegmentationModel(untrained_seg_pt)
    assert len(m.names) == 80 and m.class_id("no such class", default=-1) == -1
    rgb = np.random.default_rng(0).integers(0, 255, (96, 160, 3), dtype=np.uint8)
    masks, cls = m.masks(rgb)
    assert masks.dtype == bool and masks.shape[1:] == (96, 160) and len(cls) == len(masks)


def test_errors_name_the_file(tmp_path):
    with pytest.raises(RangebenchError, match="not found"):
        SegmentationModel(tmp_path / "missing-seg.pt")
    bad = tmp_path / "corrupt-seg.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(RangebenchError, match="corrupt-seg.pt: not a loadable segmentation model checkpoint"):
        SegmentationModel(bad)
    with pytest.raises(RangebenchError, match="is a pose model, not a segmentation model"):
        SegmentationModel(default_weights())
