"""Training data from composites (``docs/export.md``): ``export_runs(runs, out, ExportConfig())``
writes crops of placed runs' frames as an ultralytics pose dataset (the yolo-pose and COCO
keypoint dataset formats are owned by ``rangebench.poseset``)."""

from rangebench.export.dataset import ExportConfig, export_runs
from rangebench.poseset import FLIP_IDX, KPT_SHAPE, Instance, read_data_yaml, read_yolo_labels

__all__ = ["FLIP_IDX", "KPT_SHAPE", "ExportConfig", "Instance", "export_runs", "read_data_yaml", "read_yolo_labels"]
