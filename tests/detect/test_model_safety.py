"""User model files cannot run code: a ``.pt`` whose pickle calls ``os.system`` is refused
in one line on every backend (the marker it would write never appears) unless the user
trusts it; real ultralytics pose and segmentation checkpoints load through the checked
path."""

import pickle

import pytest
import torch

from rangebench.detect.backend import DetectorConfig, default_weights, load_detector
from rangebench.detect.weights import check_no_code, safe_checkpoint
from rangebench.errors import RangebenchError
from tests.helpers.payload import Payload


@pytest.fixture
def evil(tmp_path):
    marker = tmp_path / "CODE_RAN"
    path = tmp_path / "evil-pose.pt"
    torch.save({"model": Payload(marker), "train_args": {}}, path)
    return path, marker


@pytest.mark.parametrize("backend", ["torch", "openvino"])
def test_code_in_a_pose_model_is_refused(evil, backend):
    path, marker = evil
    with pytest.raises(RangebenchError) as e:
        load_detector(DetectorConfig(model=str(path), backend=backend))
    assert str(e.value) == (f"{path}: this pose model file needs code to load (posix.system), which could run "
                            f"anything; refused. Rerun with --trust-model-code only if you trust where the file "
                            f"came from")
    assert not marker.exists()


def test_code_in_a_segmentation_model_is_refused(evil):
    from rangebench.detect.segment import SegmentationModel

    path, marker = evil
    with pytest.raises(RangebenchError, match="this segmentation model file needs code to load"):
        SegmentationModel(path)
    assert not marker.exists()


def test_trust_model_code_lets_it_run(evil):
    """The explicit opt-in really hands the file to ultralytics (which runs the payload)."""
    path, marker = evil
    with pytest.raises(RangebenchError):  # after running, it is still no pose model
        load_detector(DetectorConfig(model=str(path), backend="torch", trust_model_code=True))
    assert marker.exists()


def test_real_checkpoints_load_through_the_check(tmp_path):
    from ultralytics import YOLO

    check_no_code(default_weights())  # the shipped COCO yolo11n-pose.pt
    seg = tmp_path / "tiny-seg.pt"
    YOLO("yolo11n-seg.yaml").save(str(seg))
    copy = safe_checkpoint(seg)
    assert copy != seg and copy.read_bytes() == seg.read_bytes() and copy.name == seg.name
    det = load_detector(DetectorConfig(backend="torch"))
    assert det.model_path == default_weights()


def test_not_a_checkpoint_is_one_line(tmp_path):
    bad = tmp_path / "junk.pt"
    bad.write_bytes(pickle.dumps([1, 2, 3])[:5])
    with pytest.raises(RangebenchError, match=r"junk\.pt: not a loadable model checkpoint"):
        check_no_code(bad)
