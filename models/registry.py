"""Explicit registry of the four model kinds: kind -> module class (imported on demand)."""

from __future__ import annotations

import importlib

from torch import nn

from models.config import ModelParams
from models.dims import ModelDims
from models.errors import ModelError

MODULES: dict[str, str] = {
    "tft": "models.tft.module:TFTModule",
    "mqcnn": "models.mqcnn.module:MQCNNModule",
    "seq2seq": "models.seq2seq.module:Seq2SeqModule",
    "deepar": "models.deepar.module:DeepARModule",
}


def build_module(kind: str, dims: ModelDims, params: ModelParams) -> nn.Module:
    """A fresh, untrained module of ``kind``."""
    if kind not in MODULES:
        raise ModelError(f"model kind {kind!r}: expected one of {sorted(MODULES)}")
    mod_name, cls_name = MODULES[kind].split(":")
    cls = getattr(importlib.import_module(mod_name), cls_name)
    return cls(dims, params)
