"""Artifacts: round trip, optimised path equals eager, corrupt / foreign / mismatched files."""

import dataclasses

import numpy as np
import pytest
import torch

import models
from models.api import QUANTILES, FeatureSchema, ForecastSpec, Window
from models.artifact import dims_for, load, save
from models.config import PRESETS
from models.errors import ArtifactError
from models.registry import build_module
from models.runtime import TorchForecaster
from models.synthetic import make_dataset
from models.windowing import Normalizer, Part, make_windows

torch.set_num_threads(1)
KINDS = ("tft", "mqcnn", "seq2seq", "deepar")
DS = make_dataset(4, 40, seed=3)


def _forecaster(kind: str, target: str = "cte") -> TorchForecaster:
    torch.manual_seed(0)
    schema = FeatureSchema.for_target(target)
    spec = ForecastSpec(kind, target, 3, 3, 1.0, QUANTILES, schema)
    params = PRESETS[kind]["tiny"]
    module = build_module(kind, dims_for(spec), params)
    return TorchForecaster(module, spec, Normalizer.fit(DS, schema), params=params, n_samples=400)


def _batch(schema):
    return make_windows(DS, schema, 9, 3, Part.TEST).batch(slice(0, 6))


@pytest.mark.parametrize("kind", KINDS)
def test_save_load_round_trip_gives_identical_outputs(kind, tmp_path):
    fc = _forecaster(kind)
    path = save(fc, tmp_path / f"{kind}.pt")
    back = load(path, n_samples=400)
    batch = _batch(fc.spec.schema)
    fc.reseed()
    back.reseed()
    assert np.array_equal(fc.predict_batch(batch), back.predict_batch(batch))
    assert back.spec == fc.spec
    assert back.normalizer == fc.normalizer


@pytest.mark.parametrize("kind", KINDS)
def test_optimised_path_matches_eager_within_1e5(kind):
    fc = _forecaster(kind)
    batch = _batch(fc.spec.schema)
    fc.reseed()
    fast = fc.predict_batch(batch)
    fc.reseed()
    eager = fc.eager_predict_batch(batch)
    assert fast.shape == (6, 3, len(QUANTILES))
    assert np.abs(fast - eager).max() <= 1e-5
    assert (np.diff(fast, axis=-1) >= 0).all()


@pytest.mark.parametrize("kind", ("tft", "mqcnn"))
def test_single_window_predict_equals_batch_row(kind):
    fc = _forecaster(kind)
    batch = _batch(fc.spec.schema)
    rows = fc.predict_batch(batch)
    for i in (0, 3, 3, 5):  # repeated row: exercises the static-context cache
        w = Window(*(np.asarray(f[i]) for f in batch))
        assert np.abs(fc.predict(w) - rows[i]).max() <= 1e-5


def test_corrupt_file_is_rejected_with_one_line(tmp_path):
    path = save(_forecaster("seq2seq"), tmp_path / "m.pt")
    raw = bytearray(path.read_bytes())
    path.write_bytes(bytes(raw[: len(raw) // 2]))
    with pytest.raises(ArtifactError, match="not a readable model file") as exc:
        load(path)
    assert "\n" not in str(exc.value)
    (tmp_path / "junk.pt").write_bytes(b"hello")
    with pytest.raises(ArtifactError, match="not a readable model file"):
        load(tmp_path / "junk.pt")


def test_flipped_weight_byte_fails_the_checksum(tmp_path):
    fc = _forecaster("mqcnn")
    blob_path = save(fc, tmp_path / "m.pt")
    blob = torch.load(blob_path, weights_only=True)
    name = next(iter(blob["state_dict"]))
    blob["state_dict"][name].view(-1)[0] += 1.0
    torch.save(blob, blob_path)
    with pytest.raises(ArtifactError, match="checksum"):
        load(blob_path)


def test_other_format_version_is_rejected(tmp_path):
    path = save(_forecaster("mqcnn"), tmp_path / "m.pt")
    blob = torch.load(path, weights_only=True)
    blob["format_version"] = 99
    torch.save(blob, path)
    with pytest.raises(ArtifactError, match="format version 99"):
        load(path)
    torch.save({"something": 1}, path)
    with pytest.raises(ArtifactError, match="not a companion model file"):
        load(path)


def test_schema_mismatch_names_the_field(tmp_path):
    path = save(_forecaster("tft", "cte"), tmp_path / "m.pt")
    live = dataclasses.replace(FeatureSchema.for_target("cte"), past_real=("cte_est_m",))
    with pytest.raises(ArtifactError, match="past_real"):
        load(path, schema=live)
    with pytest.raises(ArtifactError, match="target"):
        load(path, schema=FeatureSchema.for_target("he"))
    assert load(path, schema=FeatureSchema.for_target("cte")).spec.target == "cte"


def test_missing_file_and_bad_default_name(tmp_path):
    with pytest.raises(ArtifactError, match="not found"):
        models.load(tmp_path / "nope.pt")
    with pytest.raises(ArtifactError, match="default:cte or default:he"):
        models.load("default:speed")
