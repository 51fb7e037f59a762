"""The paper's dual-task intent models: classify the window and forecast the next poses.

Every model maps normalised features ``(N, T, 17, 2)`` plus the mask ``(N, T, 17)``
(see ``rangebench.intent.normalize``) to class logits ``(N, K)`` and a forecast of the
next ``horizon`` frames ``(N, horizon, 17, 2)`` in the same normalised coordinates.
The forecast is a residual on the last valid position of each joint in the window
(a zero-velocity start that the head corrects), which keeps rollouts stable.

Encoders (the paper's four dual-task families, sized for CPU):

- ``cnn_lstm`` (default): two temporal 1-D convolutions then an LSTM.
- ``lstm``: a two-layer LSTM.
- ``transformer``: encoder-only, d_model 256, 4 layers, 8 heads, learned positions,
  mean-pooled.
- ``mlp``: the flattened window through two hidden layers (no notion of time).
- ``stgcn``: a two-stream skeleton-graph network in the style of ST-GCN / 2s-AGCN: a joint
  stream (x, y, mask per COCO keypoint) and a bone stream (each keypoint minus its parent
  on the COCO skeleton), each through three spatial-graph + temporal-convolution blocks
  (normalised COCO adjacency plus a learned adjacency correction, as 2s-AGCN's adaptive
  graph); the class and forecast heads read the streams' time-and-joint mean and their
  last-frame joint mean.
"""

from __future__ import annotations

import torch
from torch import nn

N_JOINTS = 17
IN_PER_FRAME = N_JOINTS * 3  # x, y, mask

DEFAULT_HPARAMS: dict[str, dict] = {
    "cnn_lstm": {"channels": 64, "kernel": 5, "hidden": 128},
    "lstm": {"hidden": 128, "layers": 2},
    "transformer": {"d_model": 256, "layers": 4, "heads": 8, "ff": 512, "dropout": 0.1},
    "mlp": {"hidden": 512, "dropout": 0.1},
    "stgcn": {"channels": [16, 32, 48], "kernel": 5, "dropout": 0.1},
}
MODEL_NAMES: tuple[str, ...] = tuple(DEFAULT_HPARAMS)


def _last_and_mean(out, hn):
    """Last hidden state (what comes next: the forecast) with the mean over time (what
    the whole window looked like: the class); the last state alone trains slowly."""
    return torch.cat([hn[-1], out.mean(dim=1)], dim=-1)


class _CnnLstm(nn.Module):
    def __init__(self, window: int, channels: int, kernel: int, hidden: int):
        super().__init__()
        pad = kernel // 2
        self.conv = nn.Sequential(nn.Conv1d(IN_PER_FRAME, channels, kernel, padding=pad), nn.ReLU(),
                                  nn.Conv1d(channels, channels, kernel, padding=pad), nn.ReLU())
        self.lstm = nn.LSTM(channels, hidden, batch_first=True)
        self.out_dim = 2 * hidden

    def forward(self, x):  # x (N, T, C)
        h = self.conv(x.transpose(1, 2)).transpose(1, 2)
        out, (hn, _) = self.lstm(h)
        return _last_and_mean(out, hn)


class _Lstm(nn.Module):
    def __init__(self, window: int, hidden: int, layers: int):
        super().__init__()
        self.lstm = nn.LSTM(IN_PER_FRAME, hidden, num_layers=layers, batch_first=True)
        self.out_dim = 2 * hidden

    def forward(self, x):
        out, (hn, _) = self.lstm(x)
        return _last_and_mean(out, hn)


class _Transformer(nn.Module):
    def __init__(self, window: int, d_model: int, layers: int, heads: int, ff: int, dropout: float):
        super().__init__()
        self.inp = nn.Linear(IN_PER_FRAME, d_model)
        self.pos = nn.Parameter(torch.zeros(1, window, d_model))
        nn.init.normal_(self.pos, std=0.02)
        layer = nn.TransformerEncoderLayer(d_model, heads, ff, dropout, batch_first=True, norm_first=True)
        # nested tensors only speed up padded batches; ours are fixed-length
        self.enc = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d_model)
        self.out_dim = d_model

    def forward(self, x):
        h = self.enc(self.inp(x) + self.pos[:, : x.shape[1]])
        return self.norm(h.mean(dim=1))


class _Mlp(nn.Module):
    def __init__(self, window: int, hidden: int, dropout: float):
        super().__init__()
        self.net = nn.Sequential(nn.Flatten(), nn.Linear(window * IN_PER_FRAME, hidden), nn.ReLU(),
                                 nn.Dropout(dropout), nn.Linear(hidden, hidden // 2), nn.ReLU())
        self.out_dim = hidden // 2

    def forward(self, x):
        return self.net(x)


# COCO-17 skeleton: edges of the graph and each keypoint's parent for the bone stream
COCO_EDGES = ((0, 1), (0, 2), (1, 3), (2, 4), (0, 5), (0, 6), (5, 6), (5, 7), (7, 9), (6, 8), (8, 10),
              (5, 11), (6, 12), (11, 12), (11, 13), (13, 15), (12, 14), (14, 16))
BONE_PARENT = (0, 0, 0, 1, 2, 11, 12, 5, 6, 7, 8, 12, 11, 11, 12, 13, 14)


def coco_adjacency() -> torch.Tensor:
    """Symmetrically normalised COCO adjacency with self loops, D^-1/2 (A + I) D^-1/2."""
    a = torch.eye(N_JOINTS)
    for i, j in COCO_EDGES:
        a[i, j] = a[j, i] = 1.0
    d = a.sum(1).rsqrt()
    return d[:, None] * a * d[None, :]


class _GraphBlock(nn.Module):
    """Spatial graph convolution (fixed + learned adjacency) then a temporal convolution,
    with a residual connection; x (N, C, T, V)."""

    def __init__(self, c_in: int, c_out: int, kernel: int, stride: int, dropout: float):
        super().__init__()
        self.register_buffer("adj", coco_adjacency())
        self.adj_delta = nn.Parameter(torch.zeros(N_JOINTS, N_JOINTS))
        self.spatial = nn.Conv2d(c_in, c_out, 1)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.temporal = nn.Conv2d(c_out, c_out, (kernel, 1), (stride, 1), (kernel // 2, 0))
        self.bn2 = nn.BatchNorm2d(c_out)
        self.drop = nn.Dropout(dropout)
        self.res = (nn.Identity() if c_in == c_out and stride == 1 else
                    nn.Sequential(nn.Conv2d(c_in, c_out, 1, (stride, 1)), nn.BatchNorm2d(c_out)))

    def forward(self, x):
        h = torch.einsum("nctv,vw->nctw", self.spatial(x), self.adj + self.adj_delta)
        h = torch.relu(self.bn1(h))
        h = self.drop(self.bn2(self.temporal(h)))
        return torch.relu(h + self.res(x))


class _GraphStream(nn.Module):
    def __init__(self, c_in: int, channels, kernel: int, dropout: float):
        super().__init__()
        self.bn = nn.BatchNorm1d(c_in * N_JOINTS)
        blocks, c = [], c_in
        for i, co in enumerate(channels):
            blocks.append(_GraphBlock(c, co, kernel, 1 if i == 0 else 2, dropout))
            c = co
        self.blocks = nn.Sequential(*blocks)
        self.out_dim = 2 * c

    def forward(self, x):  # x (N, T, V, C)
        n, t, v, c = x.shape
        x = self.bn(x.permute(0, 2, 3, 1).reshape(n, v * c, t)).reshape(n, v, c, t).permute(0, 2, 3, 1)
        h = self.blocks(x)  # (N, C', T', V)
        return torch.cat([h.mean(dim=(2, 3)), h[:, :, -1].mean(dim=2)], dim=-1)


class _StGcn(nn.Module):
    """Two streams (joints, bones) of graph blocks; features concatenated."""

    def __init__(self, window: int, channels, kernel: int, dropout: float):
        super().__init__()
        self.joints = _GraphStream(3, channels, kernel, dropout)
        self.bones = _GraphStream(3, channels, kernel, dropout)
        self.register_buffer("parent", torch.tensor(BONE_PARENT))
        self.out_dim = self.joints.out_dim + self.bones.out_dim

    def forward(self, x):  # x (N, T, 17 * 3): 34 coordinates then 17 mask values
        n, t = x.shape[:2]
        xy = x[..., : 2 * N_JOINTS].reshape(n, t, N_JOINTS, 2)
        m = x[..., 2 * N_JOINTS:].unsqueeze(-1)
        pm = m[:, :, self.parent]
        bone = (xy - xy[:, :, self.parent]) * m * pm
        return torch.cat([self.joints(torch.cat([xy, m], -1)), self.bones(torch.cat([bone, m * pm], -1))], dim=-1)


_ENCODERS = {"cnn_lstm": _CnnLstm, "lstm": _Lstm, "transformer": _Transformer, "mlp": _Mlp, "stgcn": _StGcn}


class DualTaskModel(nn.Module):
    """Encoder + classification head + forecast head."""

    def __init__(self, name: str, n_classes: int, window: int, horizon: int, **hparams):
        super().__init__()
        if name not in _ENCODERS:
            raise ValueError(f"model must be one of {', '.join(MODEL_NAMES)}, got {name!r}")
        self.name, self.window, self.horizon = name, window, horizon
        self.encoder = _ENCODERS[name](window, **hparams)
        d = self.encoder.out_dim
        self.cls_head = nn.Linear(d, n_classes)
        self.forecast_head = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, horizon * N_JOINTS * 2))

    def forward(self, feats: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``feats`` (N, T, 17, 2), ``mask`` (N, T, 17) -> logits (N, K), forecast (N, H, 17, 2)."""
        n, t = feats.shape[:2]
        x = torch.cat([feats.reshape(n, t, -1), mask], dim=-1)
        h = self.encoder(x)
        # last valid position of every joint (0, the window centre, when never valid)
        last = (mask * torch.arange(1, t + 1, dtype=mask.dtype, device=mask.device)[None, :, None]).argmax(dim=1)
        base = torch.gather(feats, 1, last[:, None, :, None].expand(n, 1, N_JOINTS, 2))
        delta = self.forecast_head(h).reshape(n, self.horizon, N_JOINTS, 2)
        return self.cls_head(h), base + delta


def build_model(name: str, n_classes: int = 10, window: int = 60, horizon: int = 30,
                hparams: dict | None = None) -> DualTaskModel:
    """A fresh model; ``hparams`` override ``DEFAULT_HPARAMS[name]``."""
    if name not in DEFAULT_HPARAMS:
        raise ValueError(f"model must be one of {', '.join(MODEL_NAMES)}, got {name!r}")
    hp = {**DEFAULT_HPARAMS[name], **(hparams or {})}
    return DualTaskModel(name, n_classes, window, horizon, **hp)


def n_parameters(model: nn.Module) -> int:
    return int(sum(p.numel() for p in model.parameters()))
